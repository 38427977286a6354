"""Results folders: whole-folder swaps, timestamped defaults, locks, kill -9, round trips.

The kill and concurrency tests are real: the CLI in subprocesses, real signals.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

import bsrtrack
from bsrtrack.cli import main
from bsrtrack.errors import BsrtrackError
from bsrtrack.io import results_dir

SHORT = ["--set", "simulation.duration=40", "--set", "simulation.steady_window=10"]


def _default_sigint():
    # A job started in the background by a non-interactive shell (as CI may be)
    # inherits SIGINT ignored, and Python then keeps ignoring it: give the child
    # the default disposition a terminal user's process has.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _cli(*argv, cwd, **kw):
    return subprocess.Popen([sys.executable, "-m", "bsrtrack", *argv], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_default_sigint, **kw)


def _consistent(folder):
    """A run folder whose files all come from one run: seed and e_d agree across files."""
    summary = json.loads((folder / "summary.json").read_text())
    scenario = bsrtrack.load_scenario(folder / "scenario.toml")
    assert scenario.simulation.seed == summary["seed"]
    trace = pq.read_table(folder / "trace.parquet")
    ed = trace.column("e_d").to_numpy()
    n_ss = int(round(scenario.simulation.steady_window * scenario.simulation.control_rate))
    assert np.mean(ed[-n_ss:]) == pytest.approx(summary["metrics"]["ed_ss"], rel=1e-12)
    return summary["seed"]


def test_default_folders_never_collide_and_latest_points_at_the_newest(tmp_path, monkeypatch,
                                                                      capsys):
    monkeypatch.chdir(tmp_path)
    for _ in range(2):
        assert main(["run", "paper-circle", *SHORT, "--no-figures"]) == 0
    root = tmp_path / "bsrtrack-results" / "paper-circle"
    runs = sorted(p for p in root.iterdir() if p.name != "latest")
    assert len(runs) == 2 and all(_consistent(p) == 0 for p in runs)
    assert (root / "latest").resolve() == runs[-1].resolve()
    assert not [p for p in root.iterdir() if p.name.startswith(".")]  # no lock or staging litter
    assert "bsrtrack-results/paper-circle/latest" in capsys.readouterr().out


def test_overwrite_replaces_the_whole_folder(tmp_path):
    out = tmp_path / "res"
    out.mkdir()
    (out / "summary.json").write_text("{}")  # results of an earlier run ...
    (out / "trajectory.png").write_bytes(b"old")  # ... with a figure the new one will not write
    assert main(["run", "paper-circle", *SHORT, "--no-figures", "--out", str(out)]) == 2
    assert main(["run", "paper-circle", *SHORT, "--no-figures", "--out", str(out),
                 "--overwrite"]) == 0
    assert not (out / "trajectory.png").exists()
    assert _consistent(out) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]


def test_overwrite_through_the_latest_link_replaces_the_folder_it_names(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "paper-circle", *SHORT, "--no-figures", "--seed", "1"]) == 0
    latest = tmp_path / "bsrtrack-results" / "paper-circle" / "latest"
    folder = latest.resolve()
    assert main(["run", "paper-circle", *SHORT, "--no-figures", "--seed", "2", "--out",
                 str(latest), "--overwrite"]) == 0
    assert latest.is_symlink() and latest.resolve() == folder and _consistent(folder) == 2


def test_overwrite_never_replaces_a_folder_of_other_files(tmp_path, capsys):
    (tmp_path / "thesis.tex").write_text("precious")
    code = main(["run", "paper-circle", *SHORT, "--no-figures", "--out", str(tmp_path),
                 "--overwrite"])
    assert code == 2 and "did not write" in capsys.readouterr().err
    assert (tmp_path / "thesis.tex").read_text() == "precious"


def test_a_failing_block_leaves_the_old_results_and_no_staging(tmp_path):
    out = tmp_path / "res"
    with results_dir(out, label="x") as st:
        (st / "summary.json").write_text("old")
    with pytest.raises(RuntimeError), results_dir(out, label="x", overwrite=True) as st:
        (st / "summary.json").write_text("new")
        raise RuntimeError("interrupted")
    assert (out / "summary.json").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]


def test_second_writer_is_refused_while_the_first_holds_the_lock(tmp_path):
    """Two real CLI processes on one --out: the later one is refused with one line."""
    out = tmp_path / "res"
    first = _cli("run", "paper-circle", "--set", "simulation.duration=3000", "--no-figures",
                 "--out", str(out), cwd=tmp_path)
    lock = tmp_path / ".res.lock"
    deadline = time.monotonic() + 60
    while not lock.exists() and first.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    second = _cli("run", "paper-circle", *SHORT, "--no-figures", "--out", str(out),
                  "--overwrite", cwd=tmp_path)
    _, err2 = second.communicate(timeout=120)
    _, err1 = first.communicate(timeout=120)
    assert first.returncode == 0, err1
    assert second.returncode == 2
    assert err2.strip().splitlines() == [
        f"bsrtrack: error: another bsrtrack process (pid {first.pid}) is writing {out}; "
        "wait for it to finish or choose another --out"]
    assert json.loads((out / "summary.json").read_text())["metrics"]["duration"] == 3000.0


def _children(pid):
    kids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            kids.append(int(stat.parent.name))
    return kids


def _alive(pid):
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
def test_kill_9_at_any_moment_of_overwrite_leaves_old_or_new_never_a_mix(tmp_path):
    out = tmp_path / "res"
    argv = ["run", "paper-circle", "--out", str(out),
            "--overwrite"]
    t0 = time.monotonic()
    done = _cli(*argv, "--seed", "1", cwd=tmp_path)
    assert done.wait(timeout=120) == 0
    full = time.monotonic() - t0  # start-up, run, figures, trace and the final rename
    previous, outcomes = 1, []
    # Kills spread from start-up to past the end of a whole run, each with a new seed.
    for k, frac in enumerate((0.2, 0.45, 0.7, 0.85, 0.95, 1.05)):
        seed = 10 + k
        proc = _cli(*argv, "--seed", str(seed), cwd=tmp_path)
        time.sleep(frac * full)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
        found = _consistent(out)
        assert found in (previous, seed)
        outcomes.append(found == seed)
        previous = found
    # What a killed writer left behind is removed by the next one, which succeeds.
    assert main(["run", "paper-circle", *SHORT, "--out", str(out), "--overwrite", "--seed", "3",
                 "--no-figures"]) == 0
    assert _consistent(out) == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]
    assert not all(outcomes)  # some kills landed before the swap


def test_a_killed_default_run_leaves_nothing_the_next_one_keeps(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    proc = _cli("run", "paper-circle", "--set", "simulation.duration=3000", cwd=tmp_path)
    root = tmp_path / "bsrtrack-results" / "paper-circle"
    deadline = time.monotonic() + 60
    while not list(root.glob(".*.staging-*")) and time.monotonic() < deadline:
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert list(root.glob(".*.staging-*"))  # killed while writing: its staging folder stays
    assert main(["run", "paper-circle", *SHORT, "--no-figures"]) == 0
    assert sorted(p.name for p in root.iterdir())[1:] == ["latest"]  # one run folder, no litter
    assert _consistent(root / "latest") == 0


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM, signal.SIGINT])
def test_reproduce_workers_die_with_their_parent(tmp_path, sig):
    # A cached kernel: a signal that lands inside an LLVM compile waits for it to return.
    bsrtrack.simulate("paper-circle", record_every=0)
    proc = _cli("reproduce", "--out", str(tmp_path / "rep"), cwd=tmp_path)
    deadline = time.monotonic() + 60
    kids = []
    while len(kids) < 2 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
        kids = _children(proc.pid)
    assert len(kids) >= 2, "reproduce did not start its figure workers"
    proc.send_signal(sig)
    proc.wait(timeout=60)
    deadline = time.monotonic() + 10
    while any(_alive(k) for k in kids) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(_alive(k) for k in kids)
    # Interrupted, even when Python swallowed the signal's exception in a finalizer.
    assert proc.returncode != 0
    assert not (tmp_path / "rep").exists()  # interrupted: nothing published
    if sig != signal.SIGKILL:  # unwound: its staging folder is gone too
        assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_scenario_toml_reproduces_a_seeded_run_bit_for_bit(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["run", "paper-straight-los", *SHORT, "--seed", "3", "--no-figures",
                 "--out", str(a)]) == 0
    assert main(["run", str(a / "scenario.toml"), "--no-figures", "--out", str(b)]) == 0
    sa, sb = (json.loads((p / "summary.json").read_text()) for p in (a, b))
    assert sa["seed"] == sb["seed"] == 3
    assert sa["metrics"] == sb["metrics"]
    ta, tb = (pq.read_table(p / "trace.parquet").to_pandas().to_numpy() for p in (a, b))
    assert np.array_equal(ta, tb, equal_nan=True)
    prov = json.loads((a / "provenance.json").read_text())
    assert prov["bsrtrack"] == bsrtrack.__version__ and prov["seeds"] == [3]
    assert prov["numpy"] == np.__version__ and prov["status"] == sa["status"]
    assert "--seed" in prov["command"]
    c = tmp_path / "c"  # the folder itself names its scenario
    assert main(["run", str(a), "--no-figures", "--out", str(c)]) == 0
    assert json.loads((c / "summary.json").read_text())["metrics"] == sa["metrics"]


def test_every_shipped_scenario_round_trips_through_toml(tmp_path):
    for name in bsrtrack.list_scenarios():
        sc = bsrtrack.load_scenario(name, ["disturbance.events=[{kind='step', t=1.0, "
                                           "duration=2.0, tau=[0.1, 0.0, 0.0]}]"])
        path = tmp_path / f"{name}.toml"
        path.write_text(sc.to_toml())
        assert bsrtrack.load_scenario(path) == sc


def test_load_results_reads_a_run_folder_back(tmp_path):
    out = tmp_path / "r"
    assert main(["run", "paper-circle", *SHORT, "--seed", "5", "--no-figures", "--out",
                 str(out)]) == 0
    res = bsrtrack.load_results(out)
    direct = bsrtrack.simulate(bsrtrack.load_scenario("paper-circle", [
        "simulation.duration=40", "simulation.steady_window=10", "simulation.seed=5"]))
    assert res.seed == 5 and res.status == "tracking" and res.success
    assert res.metrics == json.loads((out / "summary.json").read_text())["metrics"]
    assert np.array_equal(res["e_d"], direct["e_d"]) and np.array_equal(res.x, direct.x)
    assert res.scenario == direct.scenario


def test_load_results_refuses_other_folders(tmp_path):
    with pytest.raises(BsrtrackError, match="holds no bsrtrack results"):
        bsrtrack.load_results(tmp_path)
    with pytest.raises(BsrtrackError, match="not a results folder"):
        bsrtrack.load_results(tmp_path / "missing")


def test_csv_beside_parquet_holds_the_same_doubles(tmp_path):
    out = tmp_path / "r"
    assert main(["run", "paper-circle", *SHORT, "--no-figures", "--csv", "--out", str(out)]) == 0
    csv = np.loadtxt(out / "trace.csv", delimiter=",", skiprows=1)
    par = pq.read_table(out / "trace.parquet").to_pandas().to_numpy()
    assert np.array_equal(csv, par, equal_nan=True)
    assert (out / "trace.csv").read_text().startswith("t,x,y,psi")


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"bsrtrack {bsrtrack.__version__}"


def test_no_progress_bar_or_compile_notice_for_quick_warm_runs(tmp_path):
    bsrtrack.simulate("paper-circle", record_every=0)  # warm the kernel cache
    proc = subprocess.run([sys.executable, "-m", "bsrtrack", "run", "paper-circle", *SHORT,
                           "--no-figures", "--out", str(tmp_path / "r")], capture_output=True,
                          text=True, env={**os.environ, "COLUMNS": "80"})
    assert proc.returncode == 0
    assert proc.stderr == ""


def test_fallback_swap_without_rename_exchange_and_its_recovery(tmp_path, monkeypatch):
    """Where renameat2 is missing: two renames; a writer killed between them is undone."""
    import bsrtrack.io as bio
    monkeypatch.setattr(bio, "_exchange", lambda a, b: False)
    out = tmp_path / "res"
    for text in ("old", "new"):
        with results_dir(out, label="x", overwrite=True) as st:
            (st / "summary.json").write_text(text)
    assert (out / "summary.json").read_text() == "new"
    out.rename(tmp_path / ".res.old-999")  # the state a kill between the renames leaves
    with pytest.raises(BsrtrackError, match="already holds results"):
        with results_dir(out, label="x"):
            pass
    assert (out / "summary.json").read_text() == "new"  # restored by the next writer
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]


def test_a_lost_run_exits_3_and_records_its_status_everywhere(tmp_path, capsys):
    out = tmp_path / "lost"
    assert main(["run", "paper-circle-as-printed", "--no-figures", "--out", str(out)]) == 3
    summary = json.loads((out / "summary.json").read_text())
    prov = json.loads((out / "provenance.json").read_text())
    assert summary["status"] == prov["status"] == "lost"
    assert summary["message"].startswith("lost:")
    assert bsrtrack.load_results(out).status == "lost"
    from strict_json_check import assert_strict_json
    assert assert_strict_json(out) == 2
