"""Hand-computed checks of every metric and of the PID and SMC kernels."""

import math

import numpy as np
import pytest

import bsrtrack as bt
from bsrtrack.kernels import metrics as M
from bsrtrack.kernels.outputs import N_CTRL_OUT, O_F1, O_SCALE
from bsrtrack.kernels.reference import N_REF, PSIR, VXR, VYR


def _run_metrics():
    """Four periods of h = 0.5 s against a reference at the origin, by hand below."""
    h, ss_start, settle_tol, fs = 0.5, 2, 0.1, 1.0
    ref = np.zeros((4, N_REF))
    ref[:, VXR], ref[:, VYR], ref[:, PSIR] = 0.3, 0.4, 0.0  # |v_ref| = 0.5 m/s
    # (x, y, psi, u): e_d = 5, 1, 0.05, 0.1 m; |e_theta| = 0.1, 3.0, 0.3, 0.1 rad.
    states = [(3.0, 4.0, 0.1 + 2 * math.pi, 0.1), (0.0, 1.0, -3.0, 0.2),
              (0.0, 0.05, 0.3, 0.3), (0.06, 0.08, -0.1, 0.4)]
    forces = [(1, 1, 1, 1), (1.5, 0.5, 1, 1), (1.5, 0.5, 1, 1), (0, 2, 1, 1)]
    scales = (1.0, 0.5, 1.0, 0.8)
    acc, met = np.zeros(M.N_ACC), np.zeros(M.N_MET)
    M.metrics_reset(acc)
    eds = []
    for k in range(4):
        x = np.array([states[k][0], states[k][1], states[k][2], states[k][3], 0.0, 0.0])
        out = np.zeros(N_CTRL_OUT)
        out[O_F1:O_F1 + 4], out[O_SCALE] = forces[k], scales[k]
        eds.append(M.metrics_update(acc, x, ref, k, out, k * h, h, ss_start, settle_tol, fs))
    M.metrics_finalize(acc, met, 4, ss_start, h)
    return dict(zip(M.METRIC_NAMES, met, strict=True)), eds


def test_every_metric_by_hand():
    m, eds = _run_metrics()
    assert [round(e, 12) for e, _ in eds] == [5.0, 1.0, 0.05, 0.1]
    assert [round(abs(t), 12) for _, t in eds] == [0.1, 3.0, 0.3, 0.1]  # wrapped to (-pi, pi]
    assert m["iae"] == pytest.approx(0.5 * (5 + 1 + 0.05 + 0.1))                  # 3.075
    assert m["itae"] == pytest.approx(0.5 * (0 * 5 + 0.5 * 1 + 1.0 * 0.05 + 1.5 * 0.1))  # 0.35
    assert m["ed_rmse"] == pytest.approx(math.sqrt((25 + 1 + 0.0025 + 0.01) / 4))
    assert m["effort"] == pytest.approx(0.5 * (0 + 1 + 1 + 2))  # h sum |f - f_s|
    # Total variation |f_k - f_{k-1}| = 1 + 0 + 3 N over 4 periods of 0.5 s.
    assert m["smoothness"] == pytest.approx(4.0 / 2.0)
    # Last sample above 0.1 m at t = 0.5 s (0.1 itself is not above): settled one period later.
    assert m["settling_time"] == pytest.approx(1.0)
    assert m["saturated_fraction"] == 0.5
    # Final window k >= 2: e_d 0.05, 0.1; |e_theta| 0.3, 0.1; u 0.3, 0.4.
    assert m["ed_ss"] == pytest.approx(0.075)
    assert m["ed_ss_max"] == pytest.approx(0.1)
    assert m["etheta_ss_mean"] == pytest.approx(0.2)
    assert m["etheta_ss_max"] == pytest.approx(0.3)
    assert m["etheta_max"] == pytest.approx(3.0)
    assert m["surge_ss"] == pytest.approx(0.35)
    assert m["v_ref"] == pytest.approx(0.5)
    assert m["ed_final"] == pytest.approx(0.1)
    assert m["steps_done"] == 4


def test_steady_window_covers_the_final_periods_of_a_run():
    # 10 s at 50 Hz, steady_window 2 s: the window is the last 100 of 500 periods.
    sc = bt.load_scenario("paper-circle", ["simulation.duration=10", "simulation.steady_window=2"])
    res = bt.simulate(sc)
    assert res.metrics["ed_ss"] == pytest.approx(np.mean(res["e_d"][400:]), rel=1e-12)
    assert res.metrics["ed_ss_max"] == pytest.approx(np.max(res["e_d"][400:]), rel=1e-12)
    assert res.metrics["ed_ss"] != pytest.approx(np.mean(res["e_d"][399:]), rel=1e-9)


REF = (1.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0)  # 1 m ahead on the x axis, 0.1 m/s


def test_pid_first_two_steps_by_hand():
    ctrl = bt.PIDConfig(yaw_reference="azimuth").make(period=0.02)  # x: kp 2, ki 0.1, kd 4
    ctrl.reset((0.0, 0.0, 0.0), REF)
    f = ctrl.step(0.0, (0.0, 0.0, 0.0), REF)
    # e = 1, integral e h = 0.02, rate 0: 2 * 1 + 0.1 * 0.02 + 4 * (0.1 - 0) = 2.402 N;
    # the azimuth is 0 = psi, so no yaw moment; eq. 6: f_s -+ 2.402 / 4.
    assert ctrl.demanded_wrench[0] == pytest.approx(2.402, rel=1e-12)
    assert ctrl.demanded_wrench[1] == 0.0
    np.testing.assert_allclose(f, [1 - 0.6005, 1.6005, 1.6005, 1 - 0.6005], rtol=1e-12)
    ctrl.step(0.02, (0.01, 0.0, 0.0), REF)
    # Filtered rate h / (tf + h) * dx / h = (0.02 / 0.12) * 0.5 = 1/12 m/s; integral
    # 0.02 + 0.99 * 0.02 = 0.0398; tau = 2 * 0.99 + 0.1 * 0.0398 + 4 * (0.1 - 1/12).
    assert ctrl.demanded_wrench[0] == pytest.approx(1.98 + 0.00398 + 4 * (0.1 - 1 / 12),
                                                    rel=1e-12)


def test_smc_steps_by_hand():
    ref = (1.0, 0.0, 0.1, 0.0, 0.05, 0.0, 0.0, 0.0)
    ctrl = bt.SMCConfig(yaw_reference="azimuth").make(period=0.02)  # lam 0.5, K 0.2, phi 0.1
    ctrl.reset((0.0, 0.0, 0.0), ref)
    ctrl.step(0.0, (0.0, 0.0, 0.0), ref)
    # s = de + lam e = 0.1 + 0.5 = 0.6 > phi: sat = 1; tau = m11 (a + lam de + K) + d11 v
    # = 4 (0.05 + 0.05 + 0.2) + 0 = 1.2 N.
    assert ctrl.demanded_wrench == pytest.approx((1.2, 0.0), rel=1e-12)
    ctrl.step(0.02, (0.01, 0.0, 0.0), ref)
    v = 1 / 12  # filtered rate, as for the PID
    assert ctrl.demanded_wrench[0] == pytest.approx(4 * (0.05 + 0.5 * (0.1 - v) + 0.2) + 0.14 * v,
                                                    rel=1e-12)
    # Inside the boundary layer: e = 0.01, de = 0.02, s = 0.025 -> sat(0.25) = 0.25.
    near = (0.01, 0.0, 0.02, 0.0, 0.0, 0.0, 0.0, 0.0)
    ctrl = bt.SMCConfig(yaw_reference="azimuth").make(period=0.02)
    ctrl.reset((0.0, 0.0, 0.0), near)
    ctrl.step(0.0, (0.0, 0.0, 0.0), near)
    assert ctrl.demanded_wrench[0] == pytest.approx(4 * (0.5 * 0.02 + 0.2 * 0.25), rel=1e-12)
