"""Identification: the model it fits, a short secret plant, the files it writes, bad logs."""

import math

import numpy as np
import pytest

import bsrtrack as bt
from bsrtrack.cli import main
from bsrtrack.ident import fit as F
from bsrtrack.ident.evaluate import secret_scenario, simulated_log
from bsrtrack.ident.excite import Plan, design_path, plan_scenario, write_csv
from bsrtrack.ident.logs import read_log_file
from bsrtrack.model import rk4
from bsrtrack.thrusters import wrench

#: Secret factors on [m11, m22, m33, d11, d22, d33] (from U[0.5, 1.5]).
FACTORS = np.array([1.31, 0.62, 1.18, 0.74, 1.42, 0.83])


@pytest.fixture(scope="module")
def plan(tmp_path_factory):
    """The excitation plan of the tuned ADRC+ scenario, 90 s long."""
    d = tmp_path_factory.mktemp("plan")
    p = Plan(duration=90.0)
    write_csv(d / "plan.csv", design_path(p))
    return plan_scenario(bt.load_scenario("tuned-adrc-plus"), d / "plan.csv", p)


@pytest.fixture(scope="module")
def secret_log(plan, tmp_path_factory):
    """A 90 s CSV log of the plan flown on a secret plant, camera 3 mm / 5 mrad two late."""
    truth = plan.plant.as_array() * FACTORS
    path = tmp_path_factory.mktemp("log") / "log.csv"
    simulated_log(secret_scenario(plan, truth, seed=7), path)
    return path, truth


def test_model_is_the_simulators_rk4_and_eq5():
    """simulate_poses against bsrtrack.model.rk4 and bsrtrack.thrusters.wrench, step by step."""
    rng = np.random.default_rng(0)
    p = bt.BSRParams(m11=3.0, m22=5.0, m33=2.5, d11=0.3, d22=6.0, d33=0.4)
    forces = rng.uniform(0.2, 1.8, (50, 4))
    x0 = np.array([0.1, -0.2, 0.5, 0.12, -0.01, 0.05])
    out = np.empty((50, 3))
    assert F.simulate_poses(p.as_array(), 0.0275, x0, forces, 0.02, 2, 0.01, -0.02, out)
    x = x0.copy()
    for k in range(50):
        assert np.allclose(out[k], x[:3], rtol=0, atol=1e-13)
        tu, tr = wrench(forces[k], 0.0275)
        for _ in range(2):
            x = rk4(x, (tu, 0.0, tr), 0.01, p, current=(0.01, -0.02))
    # Hand check of eq. (5) on one row: tau_u = -f1 + f2 + f3 - f4, tau_r = a(-f1 + f2 - f3 + f4).
    f = forces[0]
    assert wrench(f, 0.0275) == pytest.approx((-f[0] + f[1] + f[2] - f[3],
                                                  0.0275 * (-f[0] + f[1] - f[2] + f[3])))


def test_identifies_a_secret_plant_from_a_short_log(plan, secret_log):
    path, truth = secret_log
    from bsrtrack.ident.identify import identify
    r = identify([str(path)], bt.load_scenario("tuned-adrc-plus"), figures=False,
                 progress=lambda s: None)
    est = np.array([r["estimates"][n]["value"] for n in F.PARAMS])
    err = est / truth - 1
    assert r["latency_samples"] == 2
    # 90 s pins the yaw and surge inertia and the sway and yaw damping to 5%, all six to
    # 10%; sway inertia (a 0.2 s lag of the sway velocity here) is the weakest parameter.
    for name in ("m11", "m33", "d22", "d33"):
        assert abs(err[F.PARAMS.index(name)]) < 0.05, dict(zip(F.PARAMS, err, strict=True))
    assert np.all(np.abs(err) < 0.1), dict(zip(F.PARAMS, err, strict=True))
    # Each is consistent with its reported standard error, but the yaw inertia: its
    # standard error (0.03%) is below the 0.1-0.2% the fit leaves (docs/identify.md).
    rel = np.array([r["estimates"][n]["rel_se"] for n in F.PARAMS])
    for name in ("m11", "m22", "d11", "d22", "d33"):
        i = F.PARAMS.index(name)
        assert abs(math.log(est[i] / truth[i])) < 4 * rel[i], (name, err, rel)
    assert abs(err[F.PARAMS.index("m33")]) < 0.005
    # The fitted noise is the camera's (3 mm, 5 mrad) and held-out segments predict at that level.
    assert r["sigma"] == pytest.approx([0.003, 0.003, 0.005], rel=0.15)
    v = r["validation"]
    assert v["rms_psi"] < v["prior_rms_psi"] and v["rms_xy"] < v["prior_rms_xy"]


def test_cli_writes_a_scenario_and_a_tune_spec(secret_log, tmp_path, capsys):
    path, truth = secret_log
    out = tmp_path / "ident"
    assert main(["identify", str(path), "--out", str(out), "--latency", "2",
                 "--bootstrap", "2"]) == 0
    for name in ("identification.json", "scenario.toml", "tune.toml", "fit.png",
                 "residuals.png", "REPORT.md", "provenance.json"):
        assert (out / name).is_file(), name
    sc = bt.load_scenario(out / "scenario.toml")
    well = [F.PARAMS.index(n) for n in ("m11", "m33", "d22", "d33")]
    assert np.allclose(sc.plant.as_array()[well], truth[well], rtol=0.05)
    from bsrtrack.experiments.tune import load_tune_config
    cfg = load_tune_config(out / "tune.toml")
    assert cfg.scenarios == (str(out / "scenario.toml"),) and cfg.params
    lo, hi = cfg.randomize["plant.d33"]["low"], cfg.randomize["plant.d33"]["high"]
    assert lo < sc.plant.d33 < hi
    import json
    res = json.loads((out / "identification.json").read_text())
    assert res["bootstrap"]["resamples"] == 2 and res["solver"]["status"] > 0
    assert "95% intervals" not in capsys.readouterr().err


def _write(path, t, pose, forces):
    rows = np.column_stack([t, pose, forces])
    path.write_text("t,x,y,psi,f1,f2,f3,f4\n" + "\n".join(",".join(map(repr, r.tolist()))
                                                         for r in rows) + "\n")
    return path


@pytest.fixture(scope="module")
def good(secret_log):
    log = read_log_file(secret_log[0])
    return log.t.copy(), log.pose.copy(), log.forces.copy()


def _bad(tmp_path, capsys, t, pose, forces):
    p = _write(tmp_path / "bad.csv", t, pose, forces)
    assert main(["identify", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err and not (tmp_path / "o").exists()
    return err


def test_bad_log_too_short(good, tmp_path, capsys):
    t, pose, f = good
    err = _bad(tmp_path, capsys, t[:500], pose[:500], f[:500])
    assert "too short: 10.0 s" in err and "at least 30 s" in err


def test_bad_log_nan(good, tmp_path, capsys):
    t, pose, f = good
    pose = pose.copy()
    pose[1234, 2] = math.nan
    err = _bad(tmp_path, capsys, t, pose, f)
    assert "psi is NaN at sample 1234 (t = 24.680 s)" in err


def test_bad_log_gap(good, tmp_path, capsys):
    t, pose, f = good
    keep = np.r_[0:2000, 2010:len(t)]
    err = _bad(tmp_path, capsys, t[keep], pose[keep], f[keep])
    assert "gap of 0.220 s at t = 39.980 s" in err


def test_bad_log_stamps_backwards(good, tmp_path, capsys):
    t, pose, f = good
    t = t.copy()
    t[3001] = t[2999]
    err = _bad(tmp_path, capsys, t, pose, f)
    assert "time stamp goes backwards at sample 3001" in err


def test_bad_log_forces_outside_limits(good, tmp_path, capsys):
    t, pose, f = good
    f = f.copy()
    f[777, 2] = 2.5
    err = _bad(tmp_path, capsys, t, pose, f)
    assert "f3 = 2.5 N at t = 15.540 s is outside the thrust limits [0, 2] N" in err


def test_bad_log_no_yaw_excitation(tmp_path, capsys):
    """A straight line at constant heading: the yaw moment is zero throughout."""
    n = 3000
    t = np.arange(n) * 0.02
    rng = np.random.default_rng(1)
    # Surge steps, no yaw moment: f1 = f4 and f2 = f3 (eq. 5 gives tau_r = 0).
    s = np.where((t // 10) % 2 == 0, 0.6, 0.1)
    f = np.column_stack([1 - s / 4, 1 + s / 4, 1 + s / 4, 1 - s / 4])
    x = np.zeros(6)
    p = bt.BSRParams().as_array()
    sim = np.empty((n, 3))
    F.simulate_poses(p, 0.0275, x, f, 0.02, 2, 0.0, 0.0, sim)
    pose = sim + rng.normal(0, [0.003, 0.003, 0.005], (n, 3))
    err = _bad(tmp_path, capsys, t, pose, f)
    assert "m33 and d33 not identifiable: yaw was never excited" in err


def test_excite_writes_a_plan_serve_can_fly_and_refuses_a_short_one(tmp_path, capsys):
    out = tmp_path / "PLAN.toml"
    assert main(["excite", "tuned-adrc-plus", "--out", str(out), "--duration", "120"]) == 0
    text = capsys.readouterr().out
    assert "predicted standard errors" in text and "d33: 0.24 +-" in text
    sc = bt.load_scenario(out)
    assert sc.trajectory.path == str(tmp_path / "PLAN.csv") and sc.simulation.duration == 120
    assert main(["excite", "tuned-adrc-plus", "--out", str(tmp_path / "short.toml"),
                 "--duration", "6", "--segment", "3"]) == 2
    err = capsys.readouterr().err.strip()
    assert "not identifiable" in err and "\n" not in err
    assert not (tmp_path / "short.toml").exists()
