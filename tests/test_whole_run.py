"""Whole-run metrics (settle time, e_d after settling, integral, time off the path)
against hand-worked sequences and the trace; one definition of "lost"."""

import re
from pathlib import Path

import numpy as np
import pytest

from bsrtrack import load_scenario, simulate
from bsrtrack.kernels import metrics as M
from bsrtrack.kernels.reference import N_REF
from bsrtrack.scenario import SimulationConfig

ROOT = Path(__file__).resolve().parent.parent


def _run(ed, h, band, hold, lost):
    """The metric kernels on a made-up e_d sequence (reference at the origin)."""
    acc, met = np.zeros(M.N_ACC), np.zeros(M.N_MET)
    M.metrics_reset(acc)
    M.metrics_configure(acc, band, hold, lost)
    ref = np.zeros((len(ed), N_REF))
    out = np.zeros(40)
    out[:] = 1.0
    for k, e in enumerate(ed):
        x = np.array([e, 0.0, 0.0, 0.0, 0.0, 0.0])
        M.metrics_update(acc, x, ref, k, out, k * h, h, len(ed), 0.1, 1.0)
    M.metrics_finalize(acc, met, len(ed), len(ed), h)
    return dict(zip(M.METRIC_NAMES, met, strict=True))


def test_settle_time_by_hand():
    # h = 1 s, band 0.05 m, hold 3 s: in the band from t = 1 (broken at t = 3),
    # again from t = 4 through t = 7 (3 s): settled at t = 4.  After it the
    # largest e_d is 0.5 (t = 8); three of ten samples are above 0.15 m.
    ed = [0.2, 0.04, 0.03, 0.2, 0.01, 0.02, 0.03, 0.04, 0.5, 0.01]
    m = _run(ed, 1.0, 0.05, 3.0, 0.15)
    assert m["settle_time"] == 4.0
    assert m["ed_max_settled"] == 0.5
    assert m["off_path_fraction"] == pytest.approx(0.3)
    assert m["iae"] == pytest.approx(sum(ed))
    # Held only 2 s at the end: never settled.
    m = _run([0.2, 0.2, 0.01, 0.01, 0.01], 1.0, 0.05, 3.0, 0.15)
    assert np.isnan(m["settle_time"]) and np.isnan(m["ed_p95_settled"])


def test_p95_after_settling_is_within_a_bin():
    rng = np.random.default_rng(1)
    ed = np.concatenate([[0.3] * 5,
                         np.minimum(rng.lognormal(np.log(0.004), 0.8, 5000), 0.049)])
    m = _run(ed, 0.02, 0.05, 1.0, 0.15)
    assert m["settle_time"] == pytest.approx(5 * 0.02)
    exact = np.percentile(ed[5:], 95)
    ratio = 1 + 1 / M.SUB  # the widest bin, relative to its lower edge
    assert exact / ratio <= m["ed_p95_settled"] <= exact * ratio
    assert abs(m["ed_p95_settled"] / exact - 1) < 0.02  # interpolated within the bin
    # The bins: SUB per octave, equal widths within it.
    assert M.bin_edge(0) == M.HIST_LO and M.bin_edge(M.SUB) == 2 * M.HIST_LO
    assert M.bin_edge(M.SUB + 4) == pytest.approx(3 * M.HIST_LO)


def test_simulate_whole_run_metrics_match_the_trace():
    res = simulate(load_scenario("tuned-adrc-plus", ["simulation.duration=100"]), progress=None)
    m, ed, t = res.metrics, res["e_d"], res["t"]
    sim = res.scenario.simulation
    n_hold = round(sim.settle_hold / sim.period)
    inside = ed <= sim.settle_band
    first = next(i for i in range(len(ed) - n_hold) if inside[i:i + n_hold + 1].all())
    assert m["settle_time"] == pytest.approx(t[first], abs=1e-12)
    assert m["ed_max_settled"] == ed[first:].max()
    assert m["ed_p95_settled"] == pytest.approx(np.percentile(ed[first:], 95), rel=0.15)
    assert m["off_path_fraction"] == np.mean(ed > sim.lost_distance)
    assert m["iae"] == pytest.approx(ed.sum() * sim.period, rel=1e-12)


def test_one_definition_of_lost():
    from bsrtrack.experiments import protocol as P
    from bsrtrack.kernels.loop import OUTCOME_COMPLETED, OUTCOME_NONFINITE
    from bsrtrack.simulation import is_lost, run_status
    from bsrtrack.status import exit_code
    sim = SimulationConfig()
    met = np.full(M.N_MET, np.nan)
    # The status: the largest e_d over the final window against lost_distance.
    for ed_max, want in ((0.149, "tracking"), (0.1500001, "lost")):
        met[M.M_ED_SS_MAX] = ed_max
        met[M.M_ED_SS] = 0.01  # a small mean does not make it tracking
        status = run_status(OUTCOME_COMPLETED, met, sim)[0]
        assert status == want and is_lost(status) == (want == "lost")
    assert is_lost(run_status(OUTCOME_NONFINITE, met, sim)[0])
    # The exit code: 0 only when tracking.
    assert exit_code("tracking") == 0 and all(exit_code(s) != 0 for s in
                                              ("lost", "diverged", "failed"))
    # The protocol counts as lost exactly the runs whose status is not tracking.
    status = np.array(["tracking", "lost", "diverged", "tracking"])
    ed = np.array([0.16, 0.01, np.nan, 0.2])  # final-window means: not what decides
    d = P.distribution(ed, P.completed(status), is_lost(status))
    assert d["lost"] == 0.5 and d["diverged"] == 0.25
    assert P.LOST == sim.lost_distance
    # The command-line guide says the same (the README links to it).
    guide = (ROOT / "docs" / "getting-started.md").read_text()
    assert re.search(r"`lost`[^\n]*largest e_d over the final", guide)
    assert "counts a run as lost exactly when its status is not `tracking`" in " ".join(
        guide.split())
