"""serve on a loaded machine: a busy loop on every core, tracking next to the offline run."""

import importlib.util
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_the_deploy_extra_installs_pyserial():
    # `--link /dev/ttyUSB0:57600` needs pyserial; without it in [deploy] it was a
    # ModuleNotFoundError after a documented install.
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"][
        "optional-dependencies"]
    assert any(d.startswith("pyserial") for d in extras["deploy"])


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_a_loaded_machine_tracks_within_1_5x_of_offline(tmp_path):
    # 90 s of adrc-plus-circle in real time with one busy loop per core (normal
    # priority): the true final-window and whole-run errors against `simulate`'s.
    pytest.importorskip("pymavlink")
    spec = importlib.util.spec_from_file_location("bench_loaded", ROOT / "bench" / "loaded.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    rec = mod.measure(90.0, tmp_path)
    print(rec)
    assert rec["rc"] == [0, 0] and rec["stopped"] == "completed", rec
    assert rec["ed_ss_ratio"] <= 1.5 and rec["ed_rmse_ratio"] <= 1.5, rec
