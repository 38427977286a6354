"""The NMPC baseline: status checks and fallback, the EKF's disturbance states, a short
closed loop.  Every solve's status is counted; a failed solve is never applied."""

import numpy as np
import pytest

pytest.importorskip("casadi")

from bsrtrack import load_scenario, simulate  # noqa: E402
from bsrtrack.errors import ConfigError  # noqa: E402
from bsrtrack.model import BSRParams, rk4  # noqa: E402
from bsrtrack.nmpc import _EKF, NMPCConfig, solve_succeeded  # noqa: E402
from bsrtrack.thrusters import ThrusterParams  # noqa: E402


def test_status_rules():
    assert solve_succeeded({"return_status": "Solve_Succeeded"}, "ipopt")
    assert solve_succeeded({"return_status": "Solved_To_Acceptable_Level"}, "ipopt")
    assert not solve_succeeded({"return_status": "Maximum_Iterations_Exceeded"}, "ipopt")
    assert not solve_succeeded({"return_status": "Infeasible_Problem_Detected"}, "ipopt")
    assert solve_succeeded({"return_status": "Maximum_Iterations_Exceeded"}, "sqp-rti")
    assert solve_succeeded({"return_status": "x", "success": True}, "sqp-rti")
    assert not solve_succeeded({"return_status": "QP_FAILED"}, "sqp-rti")


def test_config_errors():
    with pytest.raises(ConfigError, match="estimator"):
        NMPCConfig(estimator="kalman")
    with pytest.raises(ConfigError, match="ekf_pose_std"):
        NMPCConfig(ekf_pose_std=(0.1, 0.1))
    assert NMPCConfig().intervals == 30  # 24 s in 0.8 s


class _FailingSolver:
    """Stands in for the CasADi solver: returns NaNs and a failure status."""

    def __init__(self, n):
        self.n = n

    def __call__(self, **kw):
        return {"x": np.full(self.n, np.nan), "lam_x": np.zeros(self.n), "lam_g": 0.0}

    def stats(self):
        return {"return_status": "Infeasible_Problem_Detected", "success": False}


def test_failed_solves_fall_back_and_are_counted():
    sc = load_scenario("adrc-plus-straight", ["simulation.duration=1.0"])
    ctrl = NMPCConfig(horizon=4.0, dt=0.8, solver="ipopt").make(sc.thrusters, 0.02, sc.plant, sc.trajectory)
    ctrl.reset((-1.0, -2.0, 0.785), None)
    f_good = ctrl.step(0.0, (-1.0, -2.0, 0.785), None)  # a real solve: a plan exists
    assert ctrl.failed_solves == 0 and ctrl._plan is not None
    ctrl.solver = _FailingSolver(len(ctrl.lbw))
    for k in range(1, 21):
        f = ctrl.step(0.02 * k, (-1.0, -2.0, 0.785), None)
    assert ctrl.failed_solves == 2  # solves at k = 10 and 20
    assert ctrl.solve_status["Infeasible_Problem_Detected"] == 2
    assert ctrl.failed_statuses == ["Infeasible_Problem_Detected"] * 2
    assert np.isfinite(f).all()
    # Still inside the first 0.8 s interval: the last good plan's first forces.
    np.testing.assert_allclose(f, f_good)
    ctrl.reset((-1.0, -2.0, 0.785), None)
    ctrl.solver = _FailingSolver(len(ctrl.lbw))
    np.testing.assert_allclose(ctrl.step(0.0, (-1.0, -2.0, 0.785), None), 1.0)  # f_static


def test_ekf_estimates_a_constant_body_force():
    """Poses from eq. 3-4 (bsrtrack.model.rk4) with a constant 0.05 N surge and
    0.004 N m yaw disturbance: the EKF's disturbance states converge to them."""
    m, thr, h = BSRParams(), ThrusterParams(), 0.02
    ekf = _EKF(NMPCConfig(), thr, m, h)
    forces = np.array([0.9, 1.1, 1.1, 0.9])  # tau_u = 0.4 N, tau_r = 0
    x = np.zeros(6)
    ekf.reset(x[:3])
    for _ in range(3000):  # 60 s
        x = rk4(x, (0.4 + 0.05, 0.0, 0.004), h, m)
        z = ekf.update(x[:3], forces)
    assert z[6] == pytest.approx(0.05, abs=0.005)
    assert z[8] == pytest.approx(0.004, abs=0.0005)
    assert z[3] == pytest.approx(x[3], abs=1e-3)


def test_short_closed_loop_tracks_and_reports_solves():
    sc = load_scenario("adrc-plus-straight", ["simulation.duration=30", "simulation.steady_window=5",
                                              "initial.pose=[-1.9, -2.0, 0.785]"])
    import dataclasses
    sc = dataclasses.replace(sc, controller=NMPCConfig(horizon=12.0, solver="ipopt"))
    res = simulate(sc, record_every=0)
    m = res.metrics
    assert res.success and m["ed_ss"] < 0.02
    assert m["solves"] == 150 and m["nmpc_failed_solves"] == 0
    assert 0 < m["solve_time_p50"] <= m["solve_time_p95"] <= m["solve_time_max"]
