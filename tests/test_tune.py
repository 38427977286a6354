"""Gain tuning: bandwidth form, the cost by hand, spec errors, reproducibility and resume."""

import csv
import dataclasses
import math
import os
import signal
import sqlite3
import subprocess
import sys
import time
import tomllib

import numpy as np
import pytest

pytest.importorskip("optuna")
pytest.importorskip("distributed")

from strict_json_check import assert_strict_json  # noqa: E402

import bsrtrack  # noqa: E402
from bsrtrack import ConfigError, load_scenario, simulate  # noqa: E402
from bsrtrack.cli import main  # noqa: E402
from bsrtrack.experiments.tune import (  # noqa: E402
    Cost,
    Param,
    TuneConfig,
    bandwidth_gains,
    cost_of,
    evaluate,
    expand_params,
    load_tune_config,
    polish_point,
    tune,
)

SPEC = """\
[tune]
scenarios = ["paper-straight-los", "paper-circle-los"]
set = ["simulation.duration=12", "simulation.steady_window=4"]
sampler = "{sampler}"
trials = {trials}
batch = 3
seeds = 3
heldout_seeds = 4
seed = 5
[tune.params]
"controller.yaw.wc" = {{ low = 0.1, high = 1.5, log = true }}
"controller.yaw.wo_ratio" = {{ low = 2.0, high = 8.0 }}
"controller.x.kp" = {{ low = 1.0, high = 8.0 }}
[tune.randomize]
"plant.m11" = {{ scale = [0.8, 1.2] }}
"initial.pose" = {{ low = [-0.1, -0.1, -0.2], high = [0.1, 0.1, 0.2] }}
[tune.cost]
statistic = "cvar"
level = 0.75
lost = 0.5
"""


@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=":0") as cluster, Client(cluster) as c:
        yield c


def spec(tmp_path, sampler="tpe", trials=6, name="t.toml"):
    p = tmp_path / name
    p.write_text(SPEC.format(sampler=sampler, trials=trials))
    return p


def test_bandwidth_gains_place_both_poles_at_minus_wc():
    g = bandwidth_gains(0.3)  # the yaw gains of paper-*-los: kp 0.09, kd 0.6, wo 1.2
    assert g == pytest.approx({"kp": 0.09, "kd": 0.6, "wo": 1.2})
    roots = np.roots([1.0, g["kd"], g["kp"]])  # s^2 + kd s + kp
    assert roots == pytest.approx([-0.3, -0.3], abs=1e-7)
    assert expand_params({"controller.yaw.wc": 0.5, "controller.yaw.wo_ratio": 6.0,
                          "controller.los_gain": 0.2}) == pytest.approx(
        {"controller.yaw.kp": 0.25, "controller.yaw.kd": 1.0, "controller.yaw.wo": 3.0,
         "controller.los_gain": 0.2})


def test_cost_statistics_and_penalties_by_hand():
    m = [0.1, 0.2, 0.3, 0.4, np.nan]
    lost = [False, False, False, True, True]  # -> values 0.1, 0.2, 0.3, 1.0, 1.0
    assert cost_of(Cost(), m, lost) == pytest.approx(2.6 / 5)
    assert cost_of(Cost(lost=2.0), m, lost) == pytest.approx(2.6 / 5 + 2.0 * 0.4)
    assert cost_of(Cost(statistic="quantile", level=0.5), m, lost) == pytest.approx(0.3)
    assert cost_of(Cost(statistic="cvar", level=0.6), m, lost) == pytest.approx(1.0)
    assert cost_of(Cost(statistic="cvar", level=0.8), m, [False] * 5) == pytest.approx(1.0)
    assert cost_of(Cost(statistic="cvar", level=0.8, lost_value=0.5), m,
                   [False] * 4 + [True]) == pytest.approx(0.5)
    eff, sat = [1.0, 2.0, 3.0, 4.0, 5.0], [0.0, 0.0, 0.5, 0.5, 1.0]
    assert cost_of(Cost(effort=0.1, saturation=2.0), m, lost, eff, sat) == pytest.approx(
        2.6 / 5 + 0.1 * 3.0 + 2.0 * 0.4)


def test_evaluate_uses_the_shipped_gains_and_the_run_metrics(tmp_path):
    cfg = load_tune_config(spec(tmp_path))
    cost, per = evaluate(cfg, None, "heldout")
    # The held-out runs by hand: seed 1_000_000 .. +3 on each scenario with its draws.
    from bsrtrack.experiments.tune import _run_set
    scenarios, seeds, draws = _run_set(cfg, "heldout")
    assert seeds.tolist() == [1_000_000, 1_000_001, 1_000_002, 1_000_003]
    sc = scenarios[0]
    import dataclasses
    i = 2
    plant = dataclasses.replace(sc.plant, m11=float(draws[0]["plant.m11"][i]))
    init = dataclasses.replace(sc.initial, pose=tuple(draws[0]["initial.pose"][i]))
    single = simulate(dataclasses.replace(sc, plant=plant, initial=init), seed=int(seeds[i]),
                      record_every=0)
    assert per[0]["scenario"] == "paper-straight-los" and per[0]["runs"] == 4
    assert 0.8 * 4.0 <= draws[0]["plant.m11"].min() and draws[0]["plant.m11"].max() <= 1.2 * 4
    ed = [simulate(dataclasses.replace(sc, plant=dataclasses.replace(
        sc.plant, m11=float(draws[0]["plant.m11"][j])), initial=dataclasses.replace(
        sc.initial, pose=tuple(draws[0]["initial.pose"][j]))), seed=int(seeds[j]),
        record_every=0).metrics["ed_ss"] for j in range(4)]
    assert single.metrics["ed_ss"] == ed[i]
    assert per[0]["median"] == pytest.approx(np.median(ed), rel=1e-12)
    assert np.isfinite(cost)


def test_geometric_cost_is_the_geometric_mean_of_the_scenarios_costs(tmp_path):
    pooled_cfg = load_tune_config(spec(tmp_path))
    geo_cfg = dataclasses.replace(pooled_cfg, cost=dataclasses.replace(pooled_cfg.cost,
                                                                       across="geometric"))
    pooled, per = evaluate(pooled_cfg, None, "heldout")
    geo, per_geo = evaluate(geo_cfg, None, "heldout")
    a, b = per[0]["cost"], per[1]["cost"]
    assert [p["cost"] for p in per_geo] == [a, b]  # the same runs
    assert geo == pytest.approx(math.sqrt(a * b), rel=1e-12)
    # The pooled CVaR of 8 runs is not the geometric mean of the two 4-run ones.
    assert pooled != pytest.approx(geo, rel=1e-6)
    with pytest.raises(ConfigError, match="tune.cost.across must be one of pooled, geometric"):
        Cost(across="harmonic")


@pytest.mark.parametrize("old, new, message", [
    ('sampler = "tpe"', 'sampler = "grid"', "tune.sampler must be one of tpe, cmaes"),
    ("trials = 4", "trials = 0", "tune.trials must be an integer >= 1"),
    ("seed = 5", "seed = 5\nheldout_first_seed = 1",
     "held-out seeds 1..4 overlap the training seeds 0..2"),
    ("seed = 5", "seed = 5\ncolour = 3", "unknown key tune.colour; valid keys of tune: batch,"),
    ("trials = 4", "trials = 4.5", "tune.trials must be an integer, got 4.5"),
    ("level = 0.75", "level = 0.75\nbogus = 1", "unknown key tune.cost.bogus; valid keys of "
     "tune.cost: across,"),
    ("level = 0.75", "level = 1.5", "tune.cost.level must be in (0, 1)"),
    ('"plant.m11" = { scale = [0.8, 1.2] }', '"plant.m11" = { scale = 2 }',
     "tune.randomize.plant.m11 must be"),
])
def test_spec_mistakes_are_one_line(tmp_path, old, new, message):
    p = tmp_path / "bad.toml"
    p.write_text(SPEC.format(sampler="tpe", trials=4).replace(old, new, 1))
    with pytest.raises(ConfigError) as exc:
        load_tune_config(p)
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_bad_params_are_refused_by_name(tmp_path, capsys):
    with pytest.raises(ConfigError, match="controller.yaw.kp, kd and wo|sets kp, kd and wo"):
        TuneConfig(scenarios=("paper-straight-los",),
                   params=(Param("controller.yaw.wc", 0.1, 1.0), Param("controller.yaw.kp", 0, 1)))
    with pytest.raises(ConfigError, match="needs low < high"):
        Param("controller.x.kp", 2.0, 1.0)
    p = tmp_path / "neg.toml"
    p.write_text(SPEC.format(sampler="tpe", trials=4).replace(
        '"controller.x.kp" = { low = 1.0', '"controller.x.wo" = { low = -1.0'))
    assert main(["tune", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert "controller.x.wo" in err and err.count("\n") == 0


def _trials(out):
    with open(out / "trials.csv") as fh:
        return list(csv.DictReader(fh))


@pytest.mark.parametrize("sampler", ["tpe", "cmaes"])
def test_tune_is_reproducible_and_writes_a_runnable_scenario(tmp_path, client, sampler):
    s = spec(tmp_path, sampler)
    a = tune(s, tmp_path / "a", client=client, progress=False)
    b = tune(s, tmp_path / "b", client=client, progress=False, plots=False)
    assert _trials(tmp_path / "a") == _trials(tmp_path / "b") and a.trials == 6
    assert a.best_params == b.best_params and a.heldout_cost == b.heldout_cost
    vals = [float(r["value"]) for r in _trials(tmp_path / "a")]
    assert a.best_value == min(vals)
    assert (tmp_path / "a" / "convergence.png").is_file()
    assert assert_strict_json(tmp_path / "a") == 2
    res = bsrtrack.load_results(tmp_path / "a")
    assert res.kind == "tune" and res.summary["result"]["best_value"] == a.best_value
    assert [r["value"] for r in res.table] == vals and type(res.table[0]["number"]) is int
    # The best scenario loads, carries the expanded bandwidth gains and runs.
    path = tmp_path / "a" / "best-paper-circle-los.toml"
    sc = load_scenario(path)
    wc, k = a.best_params["controller.yaw.wc"], a.best_params["controller.yaw.wo_ratio"]
    assert sc.controller.yaw.kp == pytest.approx(wc * wc, rel=1e-12)
    assert sc.controller.yaw.wo == pytest.approx(k * wc, rel=1e-12)
    assert sc.controller.x.kp == a.best_params["controller.x.kp"]
    assert tomllib.loads(path.read_text())["name"] == "paper-circle-los-tuned"
    assert main(["run", str(path), "--out", str(tmp_path / "run"), "--no-figures"]) in (0, 1, 3)


def test_polish_point_steps_one_parameter_from_the_best_by_hand():
    params = (Param("a", 0.1, 10.0, log=True), Param("b", 0.0, 8.0))
    done = [(0, 0.5, {"a": 1.0, "b": 4.0}), (1, 0.2, {"a": 2.0, "b": 7.5}),
            (2, 0.2, {"a": 3.0, "b": 1.0})]  # a tie: the earlier trial is the best
    # Cycle 0: a x 2, a / 2, b + 8/8, b - 8/8 (b + 1 = 8.5 is cut to the bound 8).
    assert polish_point(params, done, 0) == {"a": 4.0, "b": 7.5}
    assert polish_point(params, done, 1) == {"a": 1.0, "b": 7.5}
    assert polish_point(params, done, 2) == {"a": 2.0, "b": 8.0}
    assert polish_point(params, done, 3) == {"a": 2.0, "b": 6.5}
    # Cycle 1: the steps halve (x 2^(1/2) in log terms, 0.5 linear).
    assert polish_point(params, done, 4)["a"] == pytest.approx(2.0 * math.sqrt(2.0), rel=1e-15)
    assert polish_point(params, done, 7) == {"a": 2.0, "b": 7.0}
    # At a bound the move out of the box is skipped: b = 8 only steps down.
    at_bound = [(0, 0.1, {"a": 2.0, "b": 8.0})]
    assert polish_point(params, at_bound, 2) == {"a": 2.0, "b": 7.0}
    assert polish_point(params, at_bound, 3)["a"] == pytest.approx(2.0 * math.sqrt(2.0))
    assert polish_point(params, at_bound, 5) == {"a": 2.0, "b": 7.5}
    with pytest.raises(ConfigError, match="polish"):
        polish_point(params, [], 0)


def test_polish_trials_are_coordinate_steps_from_the_best_and_reproducible(tmp_path, client):
    s = spec(tmp_path, trials=3)
    s.write_text(s.read_text().replace("trials = 3\n", "trials = 3\npolish = 6\n"))
    cfg = load_tune_config(s)
    assert cfg.polish == 6
    a = tune(s, tmp_path / "a", client=client, progress=False, plots=False)
    b = tune(s, tmp_path / "b", client=client, progress=False, plots=False)
    rows = _trials(tmp_path / "a")
    assert rows == _trials(tmp_path / "b") and a.trials == 9 and b.best_params == a.best_params
    names = [p.name for p in cfg.params]
    for g in (3, 6):  # each polish generation (batch 3) steps from the best before it
        done = [(int(r["number"]), float(r["value"]), {n: float(r[n]) for n in names})
                for r in rows[:g]]
        for j in range(g, g + 3):
            want = polish_point(cfg.params, done, j - 3)
            assert {n: float(rows[j][n]) for n in names} == pytest.approx(want, rel=1e-12)
    assert a.best_value == min(float(r["value"]) for r in rows)
    assert "then 6 of coordinate polish" in (tmp_path / "a" / "summary.md").read_text()


def _complete(db):
    with sqlite3.connect(db) as con:
        return con.execute("select count(*) from trials where state = 'COMPLETE'").fetchone()[0]


def _partly_asked(db, n_params):
    """True when a running trial lacks some of its parameters (killed inside an ask)."""
    with sqlite3.connect(db) as con:
        counts = con.execute(
            "select count(p.param_id) from trials t left join trial_params p "
            "on p.trial_id = t.trial_id where t.state = 'RUNNING' group by t.trial_id").fetchall()
    return any(c != n_params for (c,) in counts)


@pytest.mark.timeout(120)
def test_killed_tune_resumes_to_the_uninterrupted_study(tmp_path, client):
    s = spec(tmp_path, trials=12)
    n_params = len(load_tune_config(s).params)
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "bsrtrack", "tune", str(s), "--out", str(out), "--workers", "2",
           "--no-progress"]
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                         start_new_session=True)
    t0 = time.time()
    db = out / "study.db"
    while time.time() - t0 < 60:
        try:
            if db.is_file() and _complete(db) >= 3:
                break
        except sqlite3.OperationalError:
            pass
        time.sleep(0.02)
    os.killpg(p.pid, signal.SIGKILL)  # the client and its local cluster
    p.wait(timeout=10)
    n = _complete(db)
    assert 3 <= n < 12
    assert main(["tune", str(s), "--out", str(out)]) == 2  # needs --resume
    inside_an_ask = _partly_asked(db, n_params)
    res = tune(s, out, client=client, resume=True, progress=False, plots=False)
    if inside_an_ask:
        # The kill landed in the milliseconds of an ask: that trial fails and a new one
        # takes its place, so the study differs from an uninterrupted one from there on
        # (test_a_trial_killed_inside_its_ask_is_failed_on_resume); it still completes.
        with open(out / "trials.csv") as fh:
            rows = list(csv.DictReader(fh))
        assert rows and all(all(v != "" for v in r.values()) for r in rows)
        return
    full = tune(s, tmp_path / "full", client=client, progress=False, plots=False)
    assert _trials(out) == _trials(tmp_path / "full") and res.trials == 12
    assert res.heldout_cost == full.heldout_cost


def test_python_driven_controller_runs_one_simulate_per_run():
    pytest.importorskip("casadi")
    from bsrtrack.scenario import scenario_from_dict
    d = load_scenario("paper-circle-los", ["simulation.duration=2",
                                           "simulation.steady_window=1"]).to_dict()
    d["controller"] = {"type": "nmpc", "solver": "ipopt", "horizon": 2.0, "max_iter": 10}
    sc = scenario_from_dict(d)
    cfg = TuneConfig(scenarios=(sc,), params=(Param("controller.q_pos", 10.0, 200.0),),
                     randomize={"plant.m11": {"scale": [0.9, 1.1]}}, seeds=2, heldout_seeds=1)
    cost, per = evaluate(cfg, {"controller.q_pos": 50.0})
    from bsrtrack.experiments.tune import _run_set
    _, seeds, draws = _run_set(cfg, "train")
    d["controller"]["q_pos"] = 50.0
    ed, lost = [], []
    for i, seed in enumerate(seeds):
        d["plant"]["m11"] = float(draws[0]["plant.m11"][i])
        r = simulate(scenario_from_dict(d), seed=int(seed), record_every=0)
        ed.append(r.metrics["ed_ss"])
        lost.append(r.status != "tracking" if hasattr(r, "status") else
                    not (r.success and r.metrics["converged"]))
    assert per[0]["median"] == pytest.approx(np.median(ed), rel=1e-12)
    assert cost == pytest.approx(cost_of(cfg.cost, ed, lost), rel=1e-12)


def test_a_trial_killed_inside_its_ask_is_failed_on_resume(tmp_path):
    import optuna

    from bsrtrack.experiments.tune import _distributions, _fill_generation
    cfg = load_tune_config(spec(tmp_path))
    dists = _distributions(cfg)
    storage = optuna.storages.RDBStorage(f"sqlite:///{tmp_path / 'study.db'}")
    study = optuna.create_study(study_name="bsrtrack-tune", storage=storage)
    # As a kill between two parameter writes of an ask leaves it: one parameter of several.
    name, dist = next(iter(dists.items()))
    partial = study.ask({name: dist})
    assert len(dists) > 1
    study, numbers, params = _fill_generation(cfg, study, storage, dists)
    states = {t.number: t.state for t in study.get_trials(deepcopy=False)}
    assert states[partial.number] == optuna.trial.TrialState.FAIL
    assert partial.number not in numbers and len(numbers) == cfg.batch - 1
    assert all(set(p) == set(dists) for p in params)
