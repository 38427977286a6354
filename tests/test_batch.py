"""The batch engine: same results as single runs, independent of threads and splits."""

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from bsrtrack import ConfigError, load_scenario, simulate, simulate_batch


@pytest.fixture(scope="module")
def short():
    return load_scenario("paper-circle", ["simulation.duration=30"])


def _same_metrics(batch, i, single):
    for k, v in single.metrics.items():
        got = batch.metrics[k][i]
        if v is None:
            assert np.isnan(got), k
        else:
            assert got == v, k  # bit for bit


def test_batch_run_equals_single_run_bit_for_bit(short):
    batch = simulate_batch(short, [3, 0, 11], keep="full")
    for i, seed in enumerate([3, 0, 11]):
        single = simulate(short, seed=seed)
        _same_metrics(batch, i, single)
        assert_array_equal(batch.traces[i], single.trace)
        assert_array_equal(batch.run(i).trace, single.trace)


def test_overrides_vary_parameters_per_run(short):
    m11 = np.array([3.0, 4.0, 6.0])
    kp = np.array([3.0, 4.0, 5.0])
    poses = np.array([[0.0, 0.0, 0.0], [0.1, -0.2, 0.5], [0.3, 0.0, -1.0]])
    batch = simulate_batch(short, 3, {"plant.m11": m11, "controller.x.kp": kp,
                                      "initial.pose": poses})
    for i in range(3):
        sc = load_scenario("paper-circle", ["simulation.duration=30", f"plant.m11={m11[i]}",
                                            f"controller.x.kp={kp[i]}",
                                            "initial.pose=[{}, {}, {}]".format(*poses[i])])
        _same_metrics(batch, i, simulate(sc, seed=i, record_every=0))
    assert len(set(batch.metrics["ed_rmse"])) == 3


def test_results_do_not_depend_on_threads_or_batch_split(short):
    a = simulate_batch(short, 24, threads=1)
    b = simulate_batch(short, 24, threads=2)
    c = simulate_batch(short, np.arange(10, 24))
    for k in a.metrics:
        assert_array_equal(a.metrics[k], b.metrics[k])
        assert_array_equal(a.metrics[k][10:], c.metrics[k])


def test_decimated_traces(short):
    batch = simulate_batch(short, [5], keep="decimated", decimate=10)
    assert_array_equal(batch.traces[0], simulate(short, seed=5).trace[::10])
    assert batch.record_every == 10


def test_metrics_only_keeps_no_trace(short):
    batch = simulate_batch(short, 2)
    assert batch.traces is None
    with pytest.raises(ValueError, match="metrics only"):
        batch.run(0)
    assert set(batch.summary()["ed_ss"]) == {"mean", "std"}
    assert batch.metrics["converged"].dtype == bool


def test_diverged_runs_are_flagged():
    sc = load_scenario("paper-straight", ["thrusters.f_min=-1e9", "thrusters.f_max=1e9",
                                          "simulation.duration=60"])
    batch = simulate_batch(sc, 2, {"controller.x.b0": [0.24, -0.24],
                                   "controller.y.b0": [0.24, -0.24]})
    assert batch.success.tolist() == [True, False]
    assert batch.metrics["duration"][1] < 60.0


@pytest.mark.parametrize("kwargs,match", [
    (dict(overrides={"plant.mass": [1.0]}), "unknown key plant.mass; valid keys of plant"),
    (dict(overrides={"plant.m11": [1.0, 2.0]}), "2 values for 1 runs"),
    (dict(overrides={"plant.m11": [-1.0]}), "plant.m11"),
    (dict(overrides={"simulation.duration": [5.0]}), "cannot vary per run"),
    (dict(keep="everything"), "keep must be one of"),
    (dict(threads=0), "threads must be"),
])
def test_batch_user_errors(short, kwargs, match):
    with pytest.raises(ConfigError, match=match):
        simulate_batch(short, 1, **kwargs)
