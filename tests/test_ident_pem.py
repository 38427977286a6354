"""The prediction-error fit: its Kalman filter against a plain one, and why it is there."""

import math

import numpy as np
import pytest

import bsrtrack as bt
from bsrtrack.cli import main
from bsrtrack.ident import fit as F
from bsrtrack.ident import pem
from bsrtrack.model import rk4
from bsrtrack.thrusters import wrench

A_ARM = 0.0275
H = 0.02


def _plain_filter(p, forces, pose, x0, q, s, substeps=2):
    """An extended Kalman filter written out with numpy and bsrtrack.model.rk4: central
    differences of the whole sampled step for F and G, Joseph-form update."""
    pp = bt.BSRParams(*p)

    def step(x, f, w):
        tu, tr = wrench(f, A_ARM)
        for _ in range(substeps):
            x = rk4(x, (tu + w[0], w[1], tr + w[2]), H / substeps, pp)
        return np.asarray(x, float)

    x = np.asarray(x0, float).copy()
    P = np.diag(pem._P0 ** 2)
    R = np.diag(np.asarray(s) ** 2)
    Hm = np.hstack([np.eye(3), np.zeros((3, 3))])
    out, lds = [], []
    for k in range(len(forces)):
        S = Hm @ P @ Hm.T + R
        e = pose[k] - x[:3]
        e[2] = (e[2] + math.pi) % (2 * math.pi) - math.pi
        L = np.linalg.cholesky(S)
        out.append(np.linalg.solve(L, e))
        lds.append(math.log(np.linalg.det(S)))
        K = P @ Hm.T @ np.linalg.inv(S)
        x = x + K @ e
        IKH = np.eye(6) - K @ Hm
        P = IKH @ P @ IKH.T + K @ R @ K.T
        nxt = step(x, forces[k], np.zeros(3))
        Fm = np.empty((6, 6))
        for j in range(6):
            d = np.zeros(6)
            d[j] = 1e-6
            Fm[:, j] = (step(x + d, forces[k], np.zeros(3))
                        - step(x - d, forces[k], np.zeros(3))) / 2e-6
        G = np.empty((6, 3))
        for j in range(3):
            d = np.zeros(3)
            d[j] = 1e-4
            G[:, j] = (step(x, forces[k], d) - step(x, forces[k], -d)) / 2e-4 * q[j]
        P = Fm @ P @ Fm.T + G @ G.T
        x = nxt
    return np.array(out), np.array(lds)


def test_filter_is_a_kalman_filter_of_the_simulators_model():
    """Innovations and log-determinants of the compiled filter against the plain one on
    a noisy 2 s record (the compiled one's transition is second order in h: close, not
    equal)."""
    rng = np.random.default_rng(3)
    p = bt.BSRParams(m11=3.0, m22=5.0, m33=2.5, d11=0.3, d22=6.0, d33=0.4).as_array()
    n = 100
    forces = rng.uniform(0.2, 1.8, (n, 4))
    x0 = np.array([0.1, -0.2, 0.5, 0.12, -0.01, 0.05])
    sim = np.empty((n, 3))
    F.simulate_poses(p, A_ARM, x0, forces, H, 2, 0.0, 0.0, sim)
    pose = sim + rng.normal(0, [0.003, 0.003, 0.005], (n, 3))
    q, s = np.array([0.03, 0.03, 0.0025]), np.array([0.003, 0.003, 0.005])
    res, ld = np.empty((n, 3)), np.empty(n)
    ok = pem.innovations(p, A_ARM, forces, pose, np.ones(n, bool), np.array([[0, n]]),
                         x0[None, :].copy(), H, 2, q, s, res, ld)
    ref, ref_ld = _plain_filter(p, forces, pose, x0, q, s)
    assert ok
    assert np.max(np.abs(res - ref)) < 1e-3 * np.max(np.abs(ref))
    assert np.allclose(ld, ref_ld, rtol=0, atol=1e-4)
    # Where no measurement updates the filter it predicts through: zero residual there.
    use = np.ones(n, bool)
    use[40:60] = False
    ok = pem.innovations(p, A_ARM, forces, pose, use, np.array([[0, n]]), x0[None, :].copy(),
                         H, 2, q, s, res, ld)
    assert ok and np.all(res[40:60] == 0) and np.all(ld[40:60] == 0)
    assert ld[60] > ld[39]  # the prediction through the gap widened S


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """120 s of the excitation plan closed loop on a plant with a slow sway lag
    (m22 / d22 = 0.76 s), camera 3 mm / 5 mrad two samples late, Table I forces."""
    from bsrtrack.ident.evaluate import secret_scenario, simulated_log
    from bsrtrack.ident.excite import Plan, design_path, plan_scenario, write_csv
    d = tmp_path_factory.mktemp("pem")
    plan = Plan(duration=120.0)
    write_csv(d / "plan.csv", design_path(plan))
    base = bt.load_scenario("tuned-adrc-plus")
    sc = plan_scenario(base, d / "plan.csv", plan)
    truth = base.plant.as_array() * np.array([1.2, 1.4, 0.9, 1.1, 0.92, 1.3])
    simulated_log(secret_scenario(sc, truth, seed=5), d / "log.csv")
    return d / "log.csv", truth, base


def test_pem_estimates_the_noise_and_beats_output_error_on_sway(flown):
    """Random forces answered by the controller bias the output error; the prediction error
    with the noise model estimates the random forces (Table I: uniform of widths 0.1 N, 0.1 N,
    0.008 N m, standard deviations 0.0289 N, 0.0289 N, 0.00231 N m) and the camera."""
    from bsrtrack.ident.identify import identify
    path, truth, base = flown
    kw = dict(latency=2, figures=False, progress=lambda s: None, holdout=0)
    r = identify([str(path)], base, **kw)
    oe = identify([str(path)], base, method="oe", **kw)
    est = np.array([r["estimates"][n]["value"] for n in F.PARAMS])
    est_oe = np.array([oe["estimates"][n]["value"] for n in F.PARAMS])
    err, err_oe = np.abs(est / truth - 1), np.abs(est_oe / truth - 1)
    i22 = F.PARAMS.index("m22")
    assert err[i22] < 0.1 and err[i22] < err_oe[i22], (err, err_oe)
    assert np.all(err < 0.1), err
    assert r["process_noise"] == pytest.approx([0.0289, 0.0289, 0.00231], rel=0.25)
    assert r["sigma"] == pytest.approx([0.003, 0.003, 0.005], rel=0.05)
    # At the estimate the innovations are (nearly) white.
    assert r["innovation_lag1_correlation"] < 0.05
    rel = np.array([r["estimates"][n]["rel_se"] for n in F.PARAMS])
    assert np.all(np.abs(np.log(est / truth)) < 4 * rel), (err, rel)


def test_pem_refuses_a_current(flown, tmp_path, capsys):
    path, _, _ = flown
    assert main(["identify", str(path), "--out", str(tmp_path / "o"), "--current"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith("--current is fitted by --method oe only (the prediction-error fit "
                        "has no current)") and "\n" not in err
