"""Stable-Baselines3 out of the box: its own checker and helpers, and the compiled
VecEnv adapter against SB3's DummyVecEnv (skipped without ``bsrtrack[rl]``)."""

import math
import warnings

import numpy as np
import pytest

pytest.importorskip("gymnasium")
pytest.importorskip("stable_baselines3")
from stable_baselines3.common.env_checker import check_env  # noqa: E402
from stable_baselines3.common.env_util import make_vec_env  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor  # noqa: E402

import bsrtrack.gym  # noqa: E402, F401  (registers the environments)
from bsrtrack.gym import ENV_ID, TrackEnv  # noqa: E402
from bsrtrack.gym.sb3 import TrackSB3VecEnv  # noqa: E402


@pytest.mark.parametrize("action", ["wrench", "forces"])
def test_sb3_check_env_and_make_vec_env_without_a_warning(action):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(TrackEnv(action=action), warn=True)
        venv = make_vec_env(ENV_ID, n_envs=4, env_kwargs={"action": action})
        obs = venv.reset()
        assert obs.shape == (4, 13) and obs.dtype == np.float32
        obs, rew, done, info = venv.step(np.zeros((4, venv.action_space.shape[0])))
        assert rew.shape == (4,) and not done.any() and "e_d" in info[0]
        images = venv.get_images()  # SB3 asks for rgb_array: the robots are drawn
        assert len(images) == 4 and images[0].shape == (400, 400, 3)
        venv.close()


def test_sb3_check_env_with_the_training_options():
    # The options the PPO example trains with: SB3's checker (which also resets twice with
    # one seed and compares) passes without a warning, drawn starts included.
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(TrackEnv("adrc-plus-circle", reward="inverse", velocity_weight=3.0,
                           start="drawn", repeat=5), warn=True)


def _same_info(ref, got):
    """Every key the adapter gives equals DummyVecEnv's (which has pose, reference, t too)."""
    for key, val in got.items():
        want = ref[key]
        if isinstance(val, np.ndarray):
            np.testing.assert_array_equal(val, want)
        elif key == "metrics":
            assert val.keys() == want.keys()
            for m in val:
                both_nan = isinstance(val[m], float) and math.isnan(val[m]) and math.isnan(want[m])
                assert both_nan or val[m] == want[m], m
        else:
            assert val == want, key


def test_adapter_equals_dummy_vec_env_transition_for_transition():
    # The robots start 1 m from the reference: backing off loses them, else episodes run full.
    kw = dict(scenario="paper-circle", overrides=["simulation.duration=1.0"], lost_distance=1.05)
    n = 5
    dummy = DummyVecEnv([lambda: TrackEnv(**kw) for _ in range(n)])
    fast = TrackSB3VecEnv(n, **kw)
    dummy.seed(11)
    fast.seed(11)
    np.testing.assert_array_equal(fast.reset(), dummy.reset())
    rng = np.random.default_rng(0)
    ends = {"terminated": 0, "truncated": 0}
    for _ in range(170):  # several episodes per robot: lost ones and full-length ones
        act = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
        act[:2, 0] = -np.abs(act[:2, 0])  # robots 0 and 1 back off
        act[2:, 0] = np.abs(act[2:, 0])
        want, got = dummy.step(act), fast.step(act)
        for w, g in zip(want[:3], got[:3], strict=True):
            assert g.dtype == w.dtype
            np.testing.assert_array_equal(g, w)
        for i in range(n):
            _same_info(want[3][i], got[3][i])
            assert ("terminal_observation" in got[3][i]) == bool(got[2][i])
            if got[2][i]:
                trunc = got[3][i]["TimeLimit.truncated"]
                ends["truncated" if trunc else "terminated"] += 1
                if not trunc:  # ended early: farther than lost_distance
                    assert got[3][i]["message"].startswith("lost: farther than")
    assert ends["terminated"] >= 3 and ends["truncated"] >= 3, ends


def test_adapter_trains_with_ppo_and_vec_monitor():
    from stable_baselines3 import PPO
    venv = VecMonitor(TrackSB3VecEnv(8, scenario="paper-circle",
                                     overrides=["simulation.duration=0.4"]))
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=256)
    assert model.num_timesteps == 256
    # The monitor saw whole episodes: 20 periods of 20 ms each.
    assert model.ep_info_buffer and all(e["l"] == 20 for e in model.ep_info_buffer)


def test_adapter_refuses_what_it_cannot_do():
    venv = TrackSB3VecEnv(2)
    with pytest.raises(bsrtrack.ConfigError, match="reset"):
        venv.step(np.zeros((2, 2)))
    venv.reset()
    with pytest.raises(bsrtrack.ConfigError, match="shape"):
        venv.step(np.zeros((3, 2)))
    with pytest.raises(bsrtrack.ConfigError, match="finite"):
        venv.step(np.full((2, 2), np.nan))
    assert venv.get_attr("render_mode") == [None, None]
    assert venv.env_is_wrapped(VecMonitor) == [False, False]


@pytest.mark.slow
def test_adapter_is_at_least_20_times_dummy_vec_env():
    import importlib.util
    from pathlib import Path
    spec = importlib.util.spec_from_file_location(
        "sb3_vec", Path(__file__).parent.parent / "bench" / "sb3_vec.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    dummy = DummyVecEnv([lambda: TrackEnv("paper-circle") for _ in range(16)])
    fast = TrackSB3VecEnv(1024, scenario="paper-circle")
    # Per CPU-second of this process: what other work on the machine distorts least.
    assert bench.rate(fast, 1024, 3.0, cpu=True)[1] >= 20 * bench.rate(dummy, 16, 3.0,
                                                                        cpu=True)[1]
