"""A run folder keeps the CSV its trajectory was read from, so it re-runs after the file
moves or changes."""

import json

import numpy as np

from bsrtrack.cli import main


def _csv(path, scale=1.0):
    t = np.arange(0.0, 60.01, 0.5)
    path.write_text("t,x,y\n" + "".join(f"{float(a)!r},{float(scale * np.cos(0.1 * a))!r},"
                                         f"{float(scale * np.sin(0.1 * a))!r}\n" for a in t))


def test_a_run_folder_reruns_after_its_csv_changes(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _csv(tmp_path / "path.csv")
    (tmp_path / "sc.toml").write_text(
        'name = "csvrun"\n[simulation]\nduration = 20.0\nsteady_window = 5.0\n'
        '[trajectory]\nkind = "csv"\npath = "path.csv"\n[initial]\npose = [1.0, 0.0, 1.57]\n')
    rc = main(["run", "sc.toml", "--out", "r1", "--no-figures"])
    assert rc in (0, 3)  # tracking or lost: both write the folder
    copy = tmp_path / "r1" / "trajectory.csv"
    assert copy.read_bytes() == (tmp_path / "path.csv").read_bytes()
    assert 'path = "trajectory.csv"' in (tmp_path / "r1" / "scenario.toml").read_text()
    _csv(tmp_path / "path.csv", scale=2.0)  # the original changes: the folder does not
    assert main(["run", "r1/scenario.toml", "--out", "r2", "--no-figures"]) == rc
    first, again = (json.loads((tmp_path / r / "summary.json").read_text())["metrics"]
                    for r in ("r1", "r2"))
    assert first == again
    assert main(["run", "sc.toml", "--out", "r3", "--no-figures"]) in (0, 3)
    changed = json.loads((tmp_path / "r3" / "summary.json").read_text())["metrics"]
    assert changed != first  # the check can tell a changed path apart
