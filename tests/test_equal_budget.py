"""The equal-budget study of the protocol: one `tune` procedure and budget for every controller."""

import math

import numpy as np
import pytest

from bsrtrack.errors import ConfigError
from bsrtrack.experiments import equal_budget as T
from bsrtrack.experiments import protocol as P
from bsrtrack.experiments.tune import _draws, expand_params, load_tune_config
from bsrtrack.scenario import load_scenario


def test_xy_keys_set_both_position_channels():
    out = expand_params({"controller.xy.kp": 2.5, "controller.yaw.kd": 0.7})
    assert out == {"controller.x.kp": 2.5, "controller.y.kp": 2.5, "controller.yaw.kd": 0.7}


def test_every_controller_gets_the_same_rule_and_runs():
    hand = P.controllers(tuned=False, nmpc=True)
    assert set(hand) == set(T.SPACES)
    for name, cfg in hand.items():
        for p in T.search_space(name, cfg):
            key = p.name.removeprefix("controller.").replace("xy.", "x.")
            v0 = cfg
            for part in key.split("."):
                v0 = getattr(v0, part)
            if v0 > 0:  # 1/4..4 x the hand-set value, log-uniform, within the option's bounds
                lo, hi = T.BOUNDS.get(key.removeprefix("x."), (0.0, math.inf))
                assert (p.low, p.high, p.log) == pytest.approx((max(v0 / 4, lo),
                                                                min(v0 * 4, hi), True))
            else:
                assert p.low == 0.0 and not p.log
    a = T.study_config("pid", hand["pid"])
    b = T.study_config("smc", hand["smc"])
    same = ("seeds", "heldout_seeds", "trials", "batch", "seed", "sampler", "randomize", "cost")
    assert all(getattr(a, f) == getattr(b, f) for f in same)
    assert [s.name for s in a.scenarios] == [f"{p}/mismatch" for p in P.DESIGN]
    assert not set(P.HELD_OUT) & {s.name.split("/")[0] for s in a.scenarios}


def test_offset_draws_add_to_the_scenario_value():
    cfg = T.study_config("pid", P.controllers(tuned=False)["pid"])
    sc = cfg.scenarios[1]  # the circle, starting at the origin
    d = _draws(cfg, sc, 1, 4000, 0)
    pose = d["initial.pose"]
    base = np.asarray(sc.initial.pose)
    lo, hi = np.array(T.RANDOMIZE["initial.pose"]["offset"])
    assert pose.shape == (4000, 3)
    assert np.all(pose >= base + lo) and np.all(pose <= base + hi)
    # uniform: the mean offset is near the middle of the range (4000 draws: se ~ 0.006 m)
    assert np.allclose(pose.mean(axis=0) - base, (lo + hi) / 2, atol=[0.03, 0.03, 0.15])
    f = d["plant.m11"] / sc.plant.m11
    assert f.min() >= 0.5 and f.max() <= 1.5 and abs(f.mean() - 1.0) < 0.02


def test_offset_form_in_a_spec_and_its_mistakes(tmp_path):
    body = """[tune]
scenarios = ["paper-straight-los"]
trials = 2
[tune.params]
"controller.los_gain" = {{ low = 0.05, high = 1.0 }}
[tune.randomize]
"initial.pose" = {rand}
"""
    p = tmp_path / "t.toml"
    p.write_text(body.format(rand="{ offset = [[-0.1, -0.1, -3.0], [0.1, 0.1, 3.0]] }"))
    assert load_tune_config(p).randomize["initial.pose"]["offset"][1] == [0.1, 0.1, 3.0]
    p.write_text(body.format(rand='{ offset = "wide" }'))
    with pytest.raises(ConfigError, match=r"offset = \[low, high\]"):
        load_tune_config(p)


def test_unknown_controller_is_one_line(tmp_path):
    with pytest.raises(ConfigError, match="unknown controller 'lqr'; known: adrc"):
        T.tune_all(tmp_path, names=["lqr"])


def test_tune_all_writes_a_preset_that_the_protocol_compares(tmp_path):
    from distributed import Client, LocalCluster
    budget = T.Budget(trials=2, seeds=2, heldout_seeds=2, batch=2)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=":0") as cluster, Client(cluster) as client:
        rep = T.tune_all(tmp_path, budget, names=["pid"], client=client, progress=None)
    r = rep["pid"]
    sc = load_scenario(str(tmp_path / "tuned-pid.toml"))
    assert sc.name == "tuned-pid"
    hand = P.controllers(tuned=False)["pid"]
    if r["shipped_hand"]:
        assert sc.controller == hand and r["hand_validation"] <= r["validation"]
    else:
        assert r["validation"] < r["hand_validation"]
        assert sc.controller.x.kp == pytest.approx(r["params"]["controller.xy.kp"])
        assert sc.controller.y.kp == sc.controller.x.kp
    assert math.isfinite(r["validation"]) and (tmp_path / "pid" / "study.db").is_file()
    assert P.controllers(presets=tmp_path)["pid"] == sc.controller
