"""Folders written in place (sweep, tune) take the results folders' lock; their bars follow
tqdm's own settings."""

import os
import subprocess
import sys

import pytest

from bsrtrack.errors import BsrtrackError
from bsrtrack.io import writer_lock


def test_a_second_writer_is_refused_and_the_lock_freed(tmp_path):
    out = tmp_path / "sweep"
    with writer_lock(out):
        assert (tmp_path / ".sweep.lock").read_text().strip() == str(os.getpid())
        # Another process, as a second `bsrtrack sweep` would be:
        code = ("import sys; from bsrtrack.io import writer_lock\n"
                "try:\n    with writer_lock(sys.argv[1]): pass\n"
                "except Exception as e: print(e); sys.exit(2)\n")
        proc = subprocess.run([sys.executable, "-c", code, str(out)], capture_output=True,
                              text=True)
        assert proc.returncode == 2
        assert f"another bsrtrack process (pid {os.getpid()}) is writing" in proc.stdout
    assert not (tmp_path / ".sweep.lock").exists()
    with writer_lock(out):  # free again
        pass


def test_run_sweep_and_tune_take_the_lock(tmp_path, monkeypatch):
    from bsrtrack.experiments import sweep, tune
    spec = sweep.load_sweep_spec({"sweep": {"scenario": "paper-circle",
                                            "vary": {"plant.m11": [3.0, 4.0]}}})
    out = tmp_path / "s"
    with writer_lock(out):
        with pytest.raises(BsrtrackError, match="another bsrtrack process"):
            sweep.run_sweep(spec, out, workers=1)
    cfg = tune.TuneConfig(scenarios=("paper-circle-los",),
                          params=(tune.Param("controller.yaw.kp", 0.05, 0.2),), trials=1, seeds=1,
                          heldout_seeds=1)
    out = tmp_path / "t"
    with writer_lock(out):
        with pytest.raises(BsrtrackError, match="another bsrtrack process"):
            tune.tune(cfg, out, workers=1)


def test_tqdm_disable_hides_the_sweep_and_tune_bars():
    # tqdm reads TQDM_* when it is imported, as a command run with TQDM_DISABLE=1 does.
    code = ("from bsrtrack._progress import bar\n"
            "print(bar(total=3, initial=1).disable, bar(total=3, quiet=True).disable)")
    env = {**os.environ, "TQDM_DISABLE": "1"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.split() == ["True", "True"], out.stderr
    env.pop("TQDM_DISABLE")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.split() == ["False", "True"], out.stderr
