"""One progress convention, progress(done, total), for simulate and simulate_batch; tqdm
bars only for long work; the compile notice only when numba has to compile."""

import os
import subprocess
import sys

import numpy as np

import bsrtrack
from bsrtrack._progress import callback, kernels_cached

SHORT = ["simulation.duration=20", "simulation.steady_window=5"]


class Idle:
    """A Python controller: every propeller at f_static (1 N)."""

    def reset(self, pose, reference):
        pass

    def step(self, t, pose, reference):
        return np.ones(4)


def _recorder():
    calls = []
    return calls, lambda done, total: calls.append((done, total))


def test_simulate_and_simulate_batch_share_one_callback_convention():
    sc = bsrtrack.load_scenario("paper-circle", SHORT)
    calls, cb = _recorder()
    bsrtrack.simulate(sc, controller=Idle(), record_every=0, progress=cb)
    n = sc.simulation.n_steps
    assert calls[-1] == (n, n) and len(calls) >= 100
    assert all(b[0] > a[0] and b[1] == n for a, b in zip(calls, calls[1:], strict=False))
    calls, cb = _recorder()
    bsrtrack.simulate_batch(sc, 1030, progress=cb)
    assert calls == [(512, 1030), (1024, 1030), (1030, 1030)]
    calls, cb = _recorder()
    bsrtrack.simulate(sc, record_every=0, progress=cb)  # compiled: one kernel call
    assert calls == [(n, n)]


def test_bars_stay_hidden_for_short_work(capsys):
    bsrtrack.simulate_batch("paper-circle", 4, overrides=None)
    bsrtrack.simulate(bsrtrack.load_scenario("paper-circle", SHORT), controller=Idle())
    assert capsys.readouterr().err == ""


def test_a_true_progress_opens_and_closes_a_bar(monkeypatch):
    import bsrtrack._progress as P
    monkeypatch.setattr(P, "DELAY", 0.0)
    import io
    buf = io.StringIO()
    monkeypatch.setattr(sys, "stderr", buf)
    with callback(True, 10, "work", unit="run") as report:
        for i in range(1, 11):
            report(i, 10)
    assert "work" in buf.getvalue() and "10/10" in buf.getvalue()


def test_compile_notice_follows_the_cache(tmp_path):
    bsrtrack.simulate("paper-circle", record_every=0)  # this process: compiled or loaded
    assert kernels_cached()
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "empty")}
    code = ("from bsrtrack._progress import kernels_cached, compile_notice; "
            "print(kernels_cached()); compile_notice(); compile_notice()")
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert proc.stdout.strip() == "False"
    assert proc.stderr.count("compiling the numba kernels") == 1
