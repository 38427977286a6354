"""A trained SB3 policy as a protocol controller: the training example's pipeline, the
saved policy's observation scaling against SB3's VecNormalize, the lockstep closed loop
against a hand loop, and (slow) the shipped policy's stated e_d."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("gymnasium")
pytest.importorskip("stable_baselines3")

from bsrtrack.errors import ConfigError  # noqa: E402
from bsrtrack.experiments import protocol as P  # noqa: E402
from bsrtrack.gym import TrackEnv  # noqa: E402
from bsrtrack.gym.env import env_options  # noqa: E402
from bsrtrack.gym.sb3_policy import (  # noqa: E402
    load_policy,
    policy_cell,
    run_episodes,
    save_policy,
)

ROOT = Path(__file__).parent.parent
SHIPPED = ROOT / "examples" / "ppo-circle"


def _example():
    spec = importlib.util.spec_from_file_location("train_ppo_circle",
                                                  ROOT / "examples" / "train_ppo_circle.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """The example's training for 4,096 steps on 8 robots in 6 s episodes, saved."""
    ex = _example()
    model, venv, rows, wall = ex.train(4096, 8, 0, progress=None, episode=6.0)
    folder = tmp_path_factory.mktemp("policy")
    opts = env_options(**{k: v for k, v in ex.ENV.items() if k != "scenario"})
    save_policy(folder, model, venv, vars(opts), {"training": {"steps": 4096}})
    return model, venv, rows, folder


def test_training_example_runs_and_its_policy_loads_as_sb3_saved_it(trained):
    model, venv, rows, folder = trained
    assert model.num_timesteps == 4096
    # Episodes of 60 agent steps ended in every rollout after the first: the curve has rows.
    assert len(rows) >= 2 and all(np.isfinite(r[2]) for r in rows)
    with pytest.raises(ConfigError, match="already holds a policy"):
        save_policy(folder, model, venv, {})  # never silently replaced
    policy = load_policy(folder)
    assert policy.meta["training"] == {"steps": 4096} and policy.options["repeat"] == 5
    obs = np.random.default_rng(0).normal(0.0, 2.0, (32, 13)).astype(np.float32)
    # The scaling is SB3's own VecNormalize.normalize_obs, and the actions SB3's predict.
    np.testing.assert_allclose(policy.normalize(obs), venv.normalize_obs(obs), rtol=1e-6,
                               atol=1e-6)
    np.testing.assert_allclose(
        policy.act(obs), model.predict(venv.normalize_obs(obs), deterministic=True)[0],
        rtol=1e-5, atol=1e-6)


def test_policy_cell_runs_the_protocols_draws_as_a_hand_loop_does(trained):
    policy = load_policy(trained[3])
    n = 2
    d = P.draws(n)
    ed, ok, whole, failed, _ = policy_cell(policy, "circle", P.DESIGN["circle"], "mismatch",
                                           n, d)
    assert failed is None and len(ed) == n and set(whole) == {"lost", *P.WHOLE_RUN}
    # Draw 1 by hand: the cell's scenario with the draw's overrides, seed 1, one robot.
    from bsrtrack.controller import ADRCPlusConfig
    from bsrtrack.scenario import ScenarioEditor
    sc = P.base_scenario("circle", P.DESIGN["circle"], "mismatch", ADRCPlusConfig())
    over = P.cell_overrides(sc, "circle", "mismatch", d, np.arange(n))
    sc1 = ScenarioEditor(sc, over).with_values({k: v[1] for k, v in over.items()})
    env = TrackEnv(sc1, lost_distance=10.0, **policy.options)
    obs, _ = env.reset(seed=1)
    done = False
    while not done:
        obs, _, term, trunc, info = env.step(policy.act(obs[None])[0])
        done = term or trunc
    got = {"ed_ss": ed[1], **{k: whole[k][1] for k in P.WHOLE_RUN}}
    _same_metrics(info["metrics"], got)
    assert bool(whole["lost"][1]) == (info["status"] != "tracking")
    # The draws start where the protocol starts them: draw 1's pose.
    assert sc1.initial.pose == pytest.approx(tuple(over["initial.pose"][1]))
    # run_episodes in lockstep gives the same as one by one.
    (status, met), = run_episodes(policy, [sc1], [1])
    _same_metrics(met, got)
    assert status == info["status"]


def _same_metrics(metrics, got):
    """``metrics`` (None where undefined) against the cell's arrays (NaN there)."""
    for key, want in got.items():
        value = metrics[key]
        if value is None:
            assert np.isnan(want), key
        else:
            assert value == pytest.approx(want, rel=1e-6), key


def test_a_folder_without_a_policy_or_with_a_bad_one_is_one_line(tmp_path, trained):
    import json
    import shutil
    with pytest.raises(ConfigError, match=r"no policy\.json") as err:
        load_policy(tmp_path)
    assert "\n" not in str(err.value)
    shutil.copy(trained[3] / "policy.zip", tmp_path / "policy.zip")
    good = json.loads((trained[3] / "policy.json").read_text())
    for change, msg in (({"algorithm": "DQN"}, r"algorithm must be one of SAC, PPO"),
                        ({"options": {**good["options"], "repeat": 0}}, r"repeat must be"),
                        ({"options": {**good["options"], "colour": 1}}, r"unknown key"),
                        ({"obs_var": None}, None)):
        bad = {**good, **change}
        if msg is None:
            del bad["obs_var"]
            msg = r"no 'obs_var'"
        (tmp_path / "policy.json").write_text(json.dumps(bad))
        with pytest.raises(ConfigError, match=msg) as err:
            load_policy(tmp_path)
        assert "\n" not in str(err.value)


@pytest.mark.slow
def test_the_shipped_policy_reaches_its_stated_e_d():
    from bsrtrack.io import read_json
    stated = read_json(SHIPPED / "result.json")["evaluation"]
    policy = load_policy(SHIPPED)
    n = 20
    ed, ok, whole, _, _ = policy_cell(policy, "circle", P.DESIGN["circle"], "nominal", n,
                                      P.draws(n))
    dist = P.distribution(ed, ok, whole["lost"], whole)
    # The first 20 of the stated draws, run again: the same numbers (deterministic policy).
    np.testing.assert_allclose(ed, stated["ed_ss_m"][:n], rtol=1e-6)
    assert dist["median"] <= TARGET_ED and dist["lost"] <= TARGET_LOST


#: What docs/rl.md states the shipped policy reaches on circle/nominal (protocol draws).
TARGET_ED, TARGET_LOST = 0.010, 0.0
