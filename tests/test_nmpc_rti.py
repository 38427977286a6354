"""The compiled NMPC (solver = "rti"): its QP against scipy's bounded least squares, its
Jacobians against CasADi's automatic differentiation, the input reparametrisation
against the allocator, one converged solve and closed loops against IPOPT, failed
solves, batches, configuration."""

import dataclasses
import subprocess
import sys

import numpy as np
import pytest
from scipy.optimize import lsq_linear

import bsrtrack as bt
from bsrtrack.errors import ConfigError
from bsrtrack.kernels import controllers as KC
from bsrtrack.kernels import ekf as KE
from bsrtrack.kernels import nmpc as KN
from bsrtrack.kernels.qp import QP_MAX_ITER, QP_NOT_PD, QP_OK, box_qp, qp_scratch_size
from bsrtrack.kernels.thrust import allocate_kernel
from bsrtrack.model import BSRParams
from bsrtrack.nmpc import NMPCConfig
from bsrtrack.thrusters import ThrusterParams


def _qp(H, g, lb, ub, w0=None, act=None, max_iter=500):
    n = len(g)
    w = np.zeros(n) if w0 is None else w0.copy()
    act = np.zeros(n) if act is None else act.copy()
    status, its = box_qp(H, g, lb, ub, w, act, max_iter, np.empty(qp_scratch_size(n)))
    return status, its, w, act


def _bounded_ls(rng, m, n, cond):
    U, _ = np.linalg.qr(rng.normal(size=(m, n)))
    V, _ = np.linalg.qr(rng.normal(size=(n, n)))
    J = U @ np.diag(np.logspace(0, -np.log10(cond), n)) @ V.T
    b = rng.normal(size=m) * 3.0
    lb = -rng.uniform(0.1, 1.0, n)
    ub = rng.uniform(0.1, 1.0, n)
    return J, b, lb, ub


@pytest.mark.parametrize("cond", [1.0, 1e2, 1e4, 1e6])
def test_box_qp_matches_scipy_bounded_least_squares(cond):
    """min |J w - b|^2 over a box is the QP H = J'J, g = -J'b: scipy's lsq_linear (BVLS)
    is an independent solver of the same problem."""
    rng = np.random.default_rng(int(np.log10(cond)) + 7)
    for _ in range(20):
        m, n = int(rng.integers(12, 40)), int(rng.integers(2, 12))
        J, b, lb, ub = _bounded_ls(rng, m, n, cond)
        status, _, w, act = _qp(J.T @ J, -J.T @ b, lb, ub)
        assert status == QP_OK
        ref = lsq_linear(J, b, bounds=(lb, ub), method="bvls", tol=1e-14)
        f = 0.5 * np.sum((J @ w - b) ** 2)
        f_ref = 0.5 * np.sum((J @ ref.x - b) ** 2)
        assert f <= f_ref * (1 + 1e-9) + 1e-12  # never worse than the oracle
        assert f == pytest.approx(f_ref, rel=1e-8, abs=1e-12)
        # The solution is unique (J full rank); its error grows with the condition.
        np.testing.assert_allclose(w, ref.x, atol=1e-9 * cond)
        assert np.all(w >= lb) and np.all(w <= ub)
        assert np.all(w[act < 0] == lb[act < 0]) and np.all(w[act > 0] == ub[act > 0])


def test_box_qp_warm_start_cap_and_status():
    rng = np.random.default_rng(3)
    J, b, lb, ub = _bounded_ls(rng, 40, 12, 10.0)
    H, g = J.T @ J, -J.T @ b
    status, its_cold, w, act = _qp(H, g, lb, ub)
    assert status == QP_OK and its_cold > 2 and np.any(act != 0)
    # From the optimal active set: one factorisation and the multiplier check.
    status, its, w2, _ = _qp(H, g, lb, ub, act=act)
    assert status == QP_OK and its == 1
    np.testing.assert_allclose(w2, w, atol=1e-12)
    assert _qp(H, g, lb, ub, max_iter=1)[0] == QP_MAX_ITER
    assert _qp(-H, g, lb, ub)[0] == QP_NOT_PD
    assert _qp(np.full((12, 12), np.nan), g, lb, ub)[0] == QP_NOT_PD


def _casadi_step(m, thr, h, n):
    ca = pytest.importorskip("casadi")
    from bsrtrack.nmpc import _dynamics, _rk4
    f = _rk4(ca, _dynamics(ca, m, thr.a), h / n, n)
    x, u, d = ca.SX.sym("x", 6), ca.SX.sym("f", 4), ca.SX.sym("d", 3)
    xn = f(x, u, d)
    return ca.Function("j", [x, u, d], [xn, ca.jacobian(xn, x), ca.jacobian(xn, u)])


def test_interval_model_and_jacobians_against_casadi():
    """The prediction model (the plant's RK4 kernel over eq. 5 in w) and its
    central-difference Jacobians against CasADi's model and automatic derivatives."""
    m = BSRParams(m11=4.7, m22=5.9, m33=3.1, d11=7.0, d22=9.5, d33=0.21)
    thr = ThrusterParams()
    step = _casadi_step(m, thr, 0.8, 2)
    rng = np.random.default_rng(0)
    dfdw = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])  # f = fs -+ w
    for _ in range(10):
        x = np.concatenate([rng.normal(size=2), rng.uniform(-3, 3, 1), rng.normal(0, 0.2, 3)])
        w = rng.uniform(-0.9, 0.9, 2)
        d = rng.normal(0, 0.05, 3)
        xn, A, B = np.empty(6), np.empty((6, 6)), np.empty((6, 2))
        KN.interval_jacobians(x, w[0], w[1], d, m.as_array(), thr.a, 0.8, 2, xn, A, B,
                              np.empty(12))
        forces = thr.f_static + dfdw @ w
        xr, Ar, Br = (np.array(v) for v in step(x, forces, d))
        np.testing.assert_allclose(xn, xr.ravel(), rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(A, Ar, rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(B, Br @ dfdw, rtol=1e-6, atol=1e-8)


def test_ekf_jacobian_against_casadi():
    m, thr, h = BSRParams(), ThrusterParams(), 0.02
    step = _casadi_step(m, thr, h, 1)
    z = np.array([0.3, -0.2, 2.5, 0.12, -0.03, 0.05, 0.04, -0.02, 0.003])
    forces = np.array([0.8, 1.2, 1.1, 0.95])
    tu, tr = -forces[0] + forces[1] + forces[2] - forces[3], (
        -forces[0] + forces[1] - forces[2] + forces[3]) * thr.a
    F = np.empty((9, 9))
    KE.predict_jacobian(z, tu, tr, m.as_array(), h, F, np.empty(36))
    import casadi as ca
    zs = ca.SX.sym("z", 9)
    f = _casadi_step(m, thr, h, 1)
    zn = ca.vertcat(f(zs[:6], forces, zs[6:])[0], zs[6:])
    Fr = np.array(ca.Function("F", [zs], [ca.jacobian(zn, zs)])(z))
    np.testing.assert_allclose(F, Fr, rtol=1e-6, atol=1e-9)
    del step


def test_inputs_are_the_allocator_reparametrised():
    """Eq. 6: the allocator's forces for (tau_u, tau_r) are f_static -+ w with
    w1 = tau_u/4 + tau_r/4a, w2 = tau_u/4 - tau_r/4a, and the force cost is 2|w|^2."""
    q = ThrusterParams().as_array()
    a, fs = q[0], q[1]
    rng = np.random.default_rng(5)
    for _ in range(50):
        w = rng.uniform(-0.5, 0.5, 2)
        tau_u, tau_r = 2 * (w[0] + w[1]), 2 * a * (w[0] - w[1])
        f_alloc = np.zeros(4)
        if abs(tau_u) / 4 + abs(tau_r) / (4 * a) > 1.0:
            continue
        allocate_kernel(tau_u, tau_r, q, f_alloc)
        f = np.zeros(4)
        KN._forces(w[0], w[1], q, f)
        np.testing.assert_allclose(f, f_alloc, atol=1e-14)
        assert np.sum((f - fs) ** 2) == pytest.approx(2 * np.sum(w ** 2), rel=1e-12)


def _problem(cfg=None, scenario="adrc-plus-circle"):
    sc = bt.load_scenario(scenario)
    cfg = cfg or NMPCConfig()
    h = sc.simulation.period
    cp = cfg.as_array(h, sc.nominal_model)
    ref = np.ascontiguousarray(sc.trajectory.table(np.arange(int(cfg.preview / h) + 2) * h))
    return sc, cfg, cp, sc.thrusters.as_array(), ref


def test_gauss_newton_gradient_is_the_cost_gradient():
    """g of the condensed QP against central differences of the cost it returns."""
    sc, cfg, cp, q, ref = _problem()
    n = cfg.intervals
    rng = np.random.default_rng(2)
    w = rng.uniform(-0.3, 0.3, 2 * n)
    x0 = np.array([-1.2, -1.6, 0.5, 0.05, 0.01, 0.01])
    d, wl = np.array([0.02, -0.01, 0.001]), np.array([0.1, -0.05])
    H, g = np.empty((2 * n, 2 * n)), np.empty(2 * n)
    scr = np.empty(16 * 2 * n + 80)
    KN.gn_qp(cp, q, x0, d, wl, ref, 0, w, H, g, scr)
    Hs, gs = np.empty_like(H), np.empty_like(g)
    num = np.empty(2 * n)
    for i in range(2 * n):
        e = np.zeros(2 * n)
        e[i] = 1e-6
        fp = KN.gn_qp(cp, q, x0, d, wl, ref, 0, w + e, Hs, gs, scr)
        fm = KN.gn_qp(cp, q, x0, d, wl, ref, 0, w - e, Hs, gs, scr)
        num[i] = (fp - fm) / 2e-6
    np.testing.assert_allclose(g, num, rtol=1e-5, atol=1e-6 * np.abs(num).max())
    np.testing.assert_allclose(H, H.T)
    assert np.linalg.eigvalsh(H).min() > 0


def test_one_converged_solve_equals_ipopt():
    """From a state off the path, the RTI iterated to convergence and IPOPT agree on
    the first interval's forces (the same optimal-control problem)."""
    pytest.importorskip("casadi")
    cfg = NMPCConfig(iterations=30)
    sc, _, cp, q, ref = _problem(cfg)
    x0 = np.array([-1.6, -2.3, 0.4, 0.03, -0.01, 0.005])
    d = np.array([0.03, -0.02, 0.002])
    st = np.zeros(KC.state_size(cp))
    KN.nmpc_reset(st, cp, x0[0], x0[1], x0[2], ref, 0)
    assert KN.nmpc_solve(st, cp, q, x0, d, ref, 0)
    f = np.zeros(4)
    KN._forces(st[KN.NS_PLAN], st[KN.NS_PLAN + 1], q, f)
    ip = dataclasses.replace(cfg, solver="ipopt", max_iter=300).make(
        sc.thrusters, sc.simulation.period, sc.nominal_model, sc.trajectory)
    ip._solve(0.0, x0, d)
    assert ip.failed_solves == 0
    np.testing.assert_allclose(f, ip._plan[1][0], atol=1e-3)
    # One iteration (the real-time iteration) from rest is not yet there: the test can fail.
    st1 = np.zeros_like(st)
    KN.nmpc_reset(st1, cp, x0[0], x0[1], x0[2], ref, 0)
    cp1 = cp.copy()
    cp1[KN.NP_ITERS] = 1
    KN.nmpc_solve(st1, cp1, q, x0, d, ref, 0)
    assert np.abs(st1[KN.NS_PLAN:KN.NS_PLAN + 2] - st[KN.NS_PLAN:KN.NS_PLAN + 2]).max() > 1e-3


def _draw(name, seed):
    base = bt.load_scenario(name)
    rng = np.random.default_rng(seed)
    over = [f"plant.{k}={getattr(base.plant, k) * rng.uniform(0.6, 1.4)}"
            for k in ("m11", "m22", "m33", "d11", "d22", "d33")]
    return bt.load_scenario(name, over)


def _agree(name, seed):
    sc = bt.load_scenario(name) if seed is None else _draw(name, seed)
    res = {}
    for solver in ("rti", "ipopt"):
        r = bt.simulate(dataclasses.replace(sc, controller=NMPCConfig(solver=solver)),
                        record_every=0, progress=None)
        assert r.status == "tracking" and r.metrics["nmpc_failed_solves"] == 0
        res[solver] = r.metrics["ed_ss"]
    # Same problem, one Gauss-Newton step per 0.2 s against IPOPT converged:
    # measured within 1.2% on these cells; 5% or 0.05 mm leaves room for noise.
    assert res["rti"] == pytest.approx(res["ipopt"], rel=0.05, abs=5e-5)
    return res


def test_closed_loop_agrees_with_ipopt():
    pytest.importorskip("casadi")
    _agree("adrc-plus-straight", None)
    _agree("adrc-plus-circle", 2)  # every plant parameter scaled, m11 != m22


@pytest.mark.slow
@pytest.mark.parametrize("name", ["adrc-plus-straight", "adrc-plus-circle"])
@pytest.mark.parametrize("seed", [None, 1, 2, 3])
def test_closed_loop_agrees_with_ipopt_on_mismatch_draws(name, seed):
    pytest.importorskip("casadi")
    _agree(name, seed)


def test_failed_solves_fall_back_to_the_plan_advanced():
    sc = bt.load_scenario("adrc-plus-straight")
    cfg = NMPCConfig(horizon=8.0)
    ctrl = cfg.make(sc.thrusters, 0.02, sc.nominal_model, sc.trajectory)
    pose = (-1.0, -2.0, 0.785)
    ctrl.reset(pose, None)
    ctrl.step(0.0, pose, None)  # a good solve
    assert ctrl.solves == 1 and ctrl.failed_solves == 0
    plan = ctrl.state[KN.NS_PLAN:KN.NS_PLAN + 2 * cfg.intervals].reshape(-1, 2).copy()
    ctrl.params[KN.NP_QPMAX] = 0  # every later QP hits its cap
    q = sc.thrusters.as_array()
    for k in range(1, 125):
        f = ctrl.step(0.02 * k, pose, None)
        j = int(k * 0.02 / cfg.dt + 1e-9)
        expect = np.zeros(4)
        KN._forces(plan[j, 0], plan[j, 1], q, expect)
        np.testing.assert_array_equal(f, expect)
    assert ctrl.solves == 13 and ctrl.failed_solves == 12
    # Without a plan the fallback is f_static.
    ctrl.reset(pose, None)
    np.testing.assert_array_equal(ctrl.step(0.0, pose, None), sc.thrusters.f_static)
    assert ctrl.failed_solves == 1


def test_failed_solves_are_a_metric_of_the_compiled_loop():
    sc = bt.load_scenario("adrc-plus-straight", ["simulation.duration=20",
                                                 "simulation.steady_window=5"])
    ok = bt.simulate(dataclasses.replace(sc, controller=NMPCConfig()), record_every=0)
    capped = bt.simulate(dataclasses.replace(sc, controller=NMPCConfig(qp_max_iter=1)),
                         record_every=0)
    assert ok.metrics["nmpc_failed_solves"] == 0
    assert 0 < capped.metrics["nmpc_failed_solves"] <= 100  # 100 solves in 20 s
    assert capped.status in ("tracking", "lost")  # a status, not a crash
    assert bt.simulate(sc, record_every=0).metrics["nmpc_failed_solves"] is None  # ADRC+


def test_batch_equals_simulate_and_python_interface_matches():
    sc = dataclasses.replace(bt.load_scenario("adrc-plus-circle", ["simulation.duration=30",
                                                                   "simulation.steady_window=5"]),
                             controller=NMPCConfig(estimator="ekf"))
    m11 = np.array([3.0, 5.0, 4.0])
    batch = bt.simulate_batch(sc, seeds=[4, 5, 6], overrides={"plant.m11": m11}, threads=2)
    for i, seed in enumerate([4, 5, 6]):
        one = bt.simulate(dataclasses.replace(sc, plant=dataclasses.replace(sc.plant, m11=m11[i])),
                          seed=seed, record_every=0)
        assert batch.metrics["ed_ss"][i] == one.metrics["ed_ss"]
        assert batch.metrics["nmpc_failed_solves"][i] == 0
    # The same kernel driven from Python (reference rows from the trajectory).
    res = bt.simulate(sc, record_every=0)
    py = bt.simulate(sc, record_every=0, controller=sc.controller.make(
        sc.thrusters, sc.simulation.period, sc.nominal_model, sc.trajectory))
    assert py.metrics["ed_ss"] == pytest.approx(res.metrics["ed_ss"], rel=1e-6)


@pytest.mark.parametrize("over", [{"estimator": "difference"}, {"iterations": 2},
                                  {"horizon": 16.0, "dt": 0.5}])
def test_ablation_options_run_compiled(over):
    sc = bt.load_scenario("adrc-plus-straight", ["simulation.duration=60",
                                                 "simulation.steady_window=10"])
    r = bt.simulate(dataclasses.replace(sc, controller=NMPCConfig(**over)), record_every=0)
    assert r.status == "tracking" and r.metrics["nmpc_failed_solves"] == 0


def test_config_messages_and_no_casadi():
    with pytest.raises(ConfigError, match=r"solver must be one of 'rti', 'ipopt', 'sqp-rti'"):
        NMPCConfig(solver="qp")
    with pytest.raises(ConfigError, match=r"horizon must be at most 64 intervals"):
        NMPCConfig(horizon=60.0)
    with pytest.raises(ConfigError, match="iterations"):
        NMPCConfig(iterations=0)
    assert NMPCConfig().compiled and not NMPCConfig(solver="ipopt").compiled
    with pytest.raises(ConfigError, match=r"^controller\.solver must be one of"):
        bt.load_scenario("tuned-nmpc", ['controller.solver="osqp"'])
    code = ("import sys, bsrtrack as bt\n"
            "sc = bt.load_scenario('tuned-nmpc', ["
            "'simulation.duration=2', 'simulation.steady_window=1'])\n"
            "r = bt.simulate(sc, record_every=0)\n"
            "assert sc.controller.compiled and r.metrics['nmpc_failed_solves'] == 0\n"
            "assert 'casadi' not in sys.modules, 'casadi imported'\n")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=300)


def test_serve_supervisor_runs_the_compiled_nmpc():
    """`bsrtrack serve` takes the scenario's compiled controller: the NMPC answers each
    pose and reports its wrench like the others."""
    from bsrtrack.deploy.failsafe import Supervisor
    # The NMPC preset on the straight line of Section IV-A from its start pose.
    sc = bt.load_scenario("tuned-nmpc", ['trajectory={kind="straight"}',
                                         "initial.pose=[-1.0, -2.0, 0.785398]"])
    sup = Supervisor(sc)
    replies = [sup.pose(k * 0.02, k * 20_000, tuple(sc.initial.pose)) for k in range(25)]
    assert all(r.tracking and np.isfinite(r.forces).all() for r in replies)
    assert replies[-1].internals["scale"] == 1.0
    assert sup.controller.solves == 3 and sup.controller.failed_solves == 0


def test_tune_evaluates_the_compiled_nmpc_in_batches():
    """`tune` runs a compiled controller through `simulate_batch`: the NMPC's weights
    reach the kernel (a different q_pos, a different cost)."""
    pytest.importorskip("optuna")
    from bsrtrack.experiments.tune import Param, TuneConfig, evaluate
    from bsrtrack.scenario import scenario_from_dict
    d = bt.load_scenario("adrc-plus-circle", ["simulation.duration=20",
                                              "simulation.steady_window=5",
                                              "initial.pose=[1.0, 0.0, 1.5708]"]).to_dict()
    d["controller"] = {"type": "nmpc", "horizon": 8.0}
    sc = scenario_from_dict(d)
    assert sc.controller.compiled
    cfg = TuneConfig(scenarios=(sc,), params=(Param("controller.q_pos", 10.0, 200.0),),
                     randomize={"plant.m11": {"scale": [0.9, 1.1]}}, seeds=2, heldout_seeds=1)
    c50, _ = evaluate(cfg, {"controller.q_pos": 50.0})
    c150, _ = evaluate(cfg, {"controller.q_pos": 150.0})
    assert np.isfinite(c50) and np.isfinite(c150) and c50 != c150
