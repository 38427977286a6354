"""Evaluation-suite model features, each shown quantitatively."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from bsrtrack import ConfigError, load_scenario, simulate
from bsrtrack.kernels import actuators as A
from bsrtrack.kernels import environment as E
from bsrtrack.kernels.common import normal01, stream_key
from bsrtrack.model import rk4
from bsrtrack.thrusters import Propellers


def _actuator_response(ap, cmd, f0, T, dt=0.005):
    f = np.array(f0, dtype=float)
    out = []
    for k in range(int(round(T / dt))):
        A.actuator_substep(f, np.asarray(cmd, dtype=float), ap, k * dt, dt)
        out.append(f.copy())
    return np.array(out)


def test_first_order_propeller_lag():
    # A 0.2 s time constant: after a step from 1 N to 2 N the force is
    # 1 + (1 - exp(-t / 0.2)) exactly at the substeps.
    ap = Propellers(time_constant=0.2).as_array()
    resp = _actuator_response(ap, [2.0] * 4, [1.0] * 4, 1.0)
    t = 0.005 * np.arange(1, len(resp) + 1)
    assert_allclose(resp[:, 0], 2.0 - np.exp(-t / 0.2), rtol=1e-12)
    assert resp[39, 0] == pytest.approx(1 + (1 - math.exp(-1)), rel=1e-12)  # t = 0.2 s: 63.2%


def test_wrench_step_response_through_the_loop():
    # In a closed loop the delivered surge force lags the commanded one with
    # the propellers' time constant.
    sc = load_scenario("paper-straight-los", ["propellers.time_constant=0.2",
                                              "simulation.duration=4", "disturbance.kind=none"])
    res = simulate(sc)
    cmd = res["f2"]  # held over each period
    act = res["f2_act"]  # delivered at the end of each period
    # Discrete first order: act_k = a act_{k-1} + (1 - a) cmd_k, a = exp(-h/T).
    a = math.exp(-0.02 / 0.2)
    assert_allclose(act[1:], a * act[:-1] + (1 - a) * cmd[1:], atol=1e-9)


def test_rate_limit_and_deadzone():
    ap = Propellers(rate_limit=1.0).as_array()
    resp = _actuator_response(ap, [2.0] * 4, [0.0] * 4, 1.0)
    assert np.max(np.diff(resp[:, 0], prepend=0.0)) <= 1.0 * 0.005 + 1e-15
    assert resp[-1, 0] == pytest.approx(1.0)  # 1 N/s for 1 s
    ap = Propellers(deadzone=0.1).as_array()
    resp = _actuator_response(ap, [0.05, 0.5, 0.09, 0.11], [0.0] * 4, 0.01)
    assert_allclose(resp[-1], [0.0, 0.5, 0.0, 0.11])


def test_propeller_failures():
    dead = Propellers(fail_index=3, fail_time=0.5).as_array()
    resp = _actuator_response(dead, [1.5] * 4, [1.0] * 4, 1.0)
    t = 0.005 * np.arange(len(resp))
    assert np.all(resp[t >= 0.5, 2] == 0.0) and np.all(resp[t < 0.5, 2] == 1.5)
    stuck = Propellers(fail_index=1, fail_time=0.0, fail_mode="stuck", fail_value=1.7).as_array()
    resp = _actuator_response(stuck, [0.3] * 4, [1.0] * 4, 0.1)
    assert np.all(resp[:, 0] == 1.7) and np.all(resp[:, 1] == 0.3)
    with pytest.raises(ConfigError, match="fail_index"):
        Propellers(fail_index=5)


def test_dead_propeller_degrades_tracking():
    good = simulate(load_scenario("paper-straight-los"), record_every=0).metrics["ed_ss"]
    bad = simulate(load_scenario("paper-straight-los", ["propellers.fail_index=2",
                                                        "propellers.fail_time=60"]),
                   record_every=0).metrics["ed_ss"]
    assert bad > 2 * good


def test_gauss_markov_current_variance_and_correlation_time():
    sigma, tau, h, n = 0.02, 5.0, 0.02, 400_000  # 8000 s = 1600 correlation times
    dp = np.zeros(E.N_DIST)
    dp[E.DP_GM_SIGMA], dp[E.DP_GM_TAU] = sigma, tau
    cs = np.zeros(E.N_CURRENT_STATE)
    key = stream_key(11)
    w = np.array([E.current_update(dp, cs, key, k, h)[0] for k in range(n)])
    assert np.std(w) == pytest.approx(sigma, rel=0.05)
    lag = int(tau / h)
    w0 = w - w.mean()
    rho = np.dot(w0[:-lag], w0[lag:]) / np.dot(w0, w0)
    assert rho == pytest.approx(math.exp(-1), abs=0.03)  # autocorrelation 1/e at tau


def test_constant_current_carries_the_robot():
    # At rest relative to the water and with no force, the robot drifts with the current.
    x = np.array([0.0, 0.0, 0.7, 0.0, 0.0, 0.0])
    for _ in range(100):
        x = rk4(x, (0.0, 0.0, 0.0), 0.1, current=(0.05, -0.02))
    assert_allclose(x[:2], [0.5, -0.2], atol=1e-12)
    assert_allclose(x[3:], 0.0, atol=1e-15)


def test_current_in_closed_loop_is_recorded_and_rejected():
    res = simulate(load_scenario("paper-straight-los",
                                 ["disturbance.current.velocity=[0.03, 0.0]"]))
    assert_allclose(res["vcx"], 0.03)
    assert res.metrics["ed_ss"] < 0.2  # the ESOs absorb the current


def test_wave_step_and_impulse_forces():
    dp = np.zeros(E.N_DIST)
    dp[E.DP_WAVE_U:E.DP_WAVE_R + 1] = (0.1, 0.05, 0.01)
    dp[E.DP_WAVE_OMEGA], dp[E.DP_WAVE_PHASE] = 0.8, 0.3
    dp[E.DP_HOLD] = 1
    dp[E.DP_N_EVENTS] = 2
    b = E.DP_EVENTS
    dp[b:b + 6] = (E.EVENT_STEP, 2.0, 0.0, 0.2, 0.0, 0.0)
    b += E.N_EVENT
    dp[b:b + 6] = (E.EVENT_IMPULSE, 3.0, 0.1, 0.0, 0.3, 0.0)
    out = np.zeros(3)
    key = stream_key(0)
    for t, want_u, want_v in ((1.0, 0.0, 0.0), (2.5, 0.2, 0.0), (3.05, 0.2, 0.3), (3.2, 0.2, 0.0)):
        E.disturbance_forces(dp, key, int(t / 0.02), t, out)
        s = math.sin(0.8 * t + 0.3)
        assert_allclose(out, [0.1 * s + want_u, 0.05 * s + want_v, 0.01 * s], atol=1e-15)


def test_camera_noise_latency_rate_and_dropouts():
    sc = load_scenario("paper-circle", ["camera.noise=[0.01, 0.02, 0.005]", "simulation.duration=300"])
    res = simulate(sc)
    assert np.std(res["x_meas"] - res["x"]) == pytest.approx(0.01, rel=0.05)
    assert np.std(res["y_meas"] - res["y"]) == pytest.approx(0.02, rel=0.05)
    dpsi = (res["psi_meas"] - res["psi"] + np.pi) % (2 * np.pi) - np.pi
    assert np.std(dpsi) == pytest.approx(0.005, rel=0.05)

    res = simulate(load_scenario("paper-circle", ["camera.rate=25", "camera.latency=3",
                                                  "simulation.duration=20"]))
    # A sample every 2 periods, delivered 3 samples (6 periods) late.
    k = np.arange(40, len(res["t"]))
    taken = (k // 2) * 2 - 6
    assert_allclose(res["x_meas"][k], res["x"][taken], atol=1e-15)

    res = simulate(load_scenario("paper-circle", ["camera.dropout=0.3", "simulation.duration=200"]))
    changed = np.diff(res["x_meas"]) != 0
    assert np.mean(~changed) == pytest.approx(0.3, abs=0.03)


def test_camera_rate_must_divide_control_rate():
    with pytest.raises(ConfigError, match="must divide"):
        simulate(load_scenario("paper-circle", ["camera.rate=30"]))


def test_model_mismatch_reaches_model_based_controllers_only():
    import dataclasses

    from bsrtrack import SMCConfig
    from bsrtrack.model import BSRParams
    base = load_scenario("paper-circle-los", ["simulation.duration=60"])
    wrong = dataclasses.replace(base, model=BSRParams(m11=8.0, m33=8.0))
    # The ADRC does not use the model ...
    assert simulate(base).metrics == simulate(wrong).metrics
    # ... the sliding-mode controller does.
    smc = dataclasses.replace(base, controller=SMCConfig())
    smc_wrong = dataclasses.replace(wrong, controller=SMCConfig())
    assert simulate(smc).metrics["ed_rmse"] != simulate(smc_wrong).metrics["ed_rmse"]


def test_normal_draws_are_standard():
    key = stream_key(5)
    z = np.array([normal01(key, i) for i in range(200_000)])
    assert abs(z.mean()) < 0.01 and z.std() == pytest.approx(1.0, rel=0.01)
