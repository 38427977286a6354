"""Closed loop: reproduction regression, determinism, divergence, records."""

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from bsrtrack import load_scenario, simulate
from bsrtrack.simulation import SUMMARY_KEYS


@pytest.fixture(scope="module")
def paper():
    return {n: simulate(n) for n in ("paper-straight", "paper-circle",
                                     "paper-straight-as-printed", "paper-circle-as-printed",
                                     "paper-straight-los")}


def test_reproduces_paper_distance_errors_and_speeds(paper):
    s, c = paper["paper-straight"].metrics, paper["paper-circle"].metrics
    assert s["ed_ss"] == pytest.approx(0.087, rel=0.10)
    assert c["ed_ss"] == pytest.approx(0.059, rel=0.10)
    assert s["surge_ss"] == pytest.approx(0.15, rel=0.05)
    assert c["surge_ss"] == pytest.approx(0.10, rel=0.05)
    assert s["converged"] and c["converged"]


def test_reproduction_regression_pins(paper):
    # Values of this implementation from `bsrtrack reproduce` (seed 0, its
    # REPORT.md and the README table); a change here is a change of behaviour
    # and must be explained.
    pins = {"paper-straight": (0.08954, 0.15059), "paper-circle": (0.05937, 0.10062),
            "paper-straight-los": (0.08701, 0.15001)}
    for name, (ed, u) in pins.items():
        m = paper[name].metrics
        assert m["ed_ss"] == pytest.approx(ed, abs=2e-5), name
        assert m["surge_ss"] == pytest.approx(u, abs=2e-5), name


def test_los_reading_matches_paper_heading_on_the_line(paper):
    m = paper["paper-straight-los"].metrics
    assert m["ed_ss"] == pytest.approx(0.087, rel=0.02)
    assert m["etheta_ss_max"] < 0.003


def test_as_printed_runs_to_the_end_without_converging(paper):
    for name in ("paper-straight-as-printed", "paper-circle-as-printed"):
        res = paper[name]
        assert res.status == "lost" and not res.success
        assert res.metrics["duration"] == pytest.approx(150.0)
        assert not res.metrics["converged"]
        assert res.metrics["ed_ss"] > 0.3
        assert res.metrics["saturated_fraction"] > 0.9


def test_summary_has_the_documented_keys(paper):
    summary = paper["paper-circle"].summary()
    assert set(summary) == {"status", "message", "shaping", *SUMMARY_KEYS}
    assert summary["status"] == "tracking" and summary["message"].startswith("tracking: ")


def test_same_seed_same_run_other_seed_other_run():
    sc = load_scenario("paper-circle", ["simulation.duration=20"])
    a, b, c = simulate(sc), simulate(sc), simulate(sc, seed=1)
    assert_array_equal(a.trace, b.trace)
    assert not np.array_equal(a["x"], c["x"])


def test_metrics_do_not_depend_on_recording():
    sc = load_scenario("paper-straight", ["simulation.duration=40"])
    full, none, some = simulate(sc), simulate(sc, record_every=0), simulate(sc, record_every=7)
    assert full.metrics == none.metrics == some.metrics
    assert_array_equal(some.trace, full.trace[::7])


def test_disturbance_is_uniform_with_table_one_amplitude():
    res = simulate(load_scenario("paper-straight", ["simulation.duration=200"]))
    d = res["tau_du"]
    assert d.min() >= -0.05 and d.max() < 0.05
    # Uniform on [-0.05, 0.05): variance 0.1^2 / 12.
    assert np.var(d) == pytest.approx(0.1 ** 2 / 12, rel=0.05)
    assert np.var(res["tau_dr"]) == pytest.approx(0.008 ** 2 / 12, rel=0.05)
    assert abs(np.corrcoef(d[:-1], d[1:])[0, 1]) < 0.05


def test_disturbance_hold():
    res = simulate(load_scenario("paper-straight", ["simulation.duration=2",
                                                    "disturbance.hold=5"]))
    d = res["tau_du"]
    assert np.all(d[0:5] == d[0]) and d[5] != d[4]


def test_divergence_is_detected_and_reported():
    # Wrong-sign b0 with unbounded thrust is positive feedback.
    sc = load_scenario("paper-straight", ["controller.x.b0=-0.24", "controller.y.b0=-0.24",
                                          "thrusters.f_min=-1e9", "thrusters.f_max=1e9"])
    res = simulate(sc)
    assert not res.success
    assert "diverged" in res.message
    assert res.metrics["duration"] < 150.0
    assert not res.metrics["converged"]
    assert len(res["t"]) == res.metrics["steps_done"]


def test_result_signals_and_pandas():
    res = simulate(load_scenario("paper-circle", ["simulation.duration=2"]))
    assert res.x.shape == (100,)
    assert res["t"][1] == pytest.approx(0.02)
    with pytest.raises(KeyError, match="signals"):
        res["nope"]
    pd = pytest.importorskip("pandas")
    df = res.to_pandas()
    assert isinstance(df, pd.DataFrame) and "e_d" in df.columns


def test_plot_returns_axes(tmp_path):
    pytest.importorskip("matplotlib")
    from bsrtrack.plots import save_figures
    res = simulate(load_scenario("paper-circle", ["simulation.duration=2"]))
    ax = res.plot()
    assert ax.get_xlabel() == "x [m]"
    paths = save_figures(res, tmp_path)
    assert all((tmp_path / p.split("/")[-1]).stat().st_size > 1000 for p in paths)
