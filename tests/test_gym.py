"""Gymnasium environments: checker, determinism, equality with the compiled loop, autoreset."""

import subprocess
import sys
import warnings

import numpy as np
import pytest

import bsrtrack as bt

gym = pytest.importorskip("gymnasium")
import bsrtrack.gym  # noqa: E402, F401  (registers the environments)
from bsrtrack.gym import ENV_ID, OBS_NAMES, TrackEnv, TrackVectorEnv  # noqa: E402


def test_import_bsrtrack_imports_neither_gymnasium_nor_control():
    code = ("import sys, bsrtrack; bad = [m for m in ('gymnasium', 'control', 'xarray', "
            "'pandas', 'matplotlib') if m in sys.modules]; print(bad); assert not bad")
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)


@pytest.mark.parametrize("name", bt.list_scenarios())
def test_env_checker_passes_on_every_shipped_scenario(name):
    from gymnasium.utils.env_checker import check_env
    for action in ("wrench", "forces"):
        env = gym.make(ENV_ID, scenario=name, action=action)
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # no warning either
            check_env(env.unwrapped, skip_render_check=True)
        assert env.action_space.dtype == np.float32 and (env.action_space.high == 1).all()
        assert np.isfinite(env.observation_space.low).all()


def test_env_checker_with_rendering_and_the_image():
    from gymnasium.utils.env_checker import check_env
    env = gym.make(ENV_ID, render_mode="rgb_array", action="forces")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    env.reset(seed=0)
    for _ in range(400):
        *_, term, trunc, _ = env.step(np.array([-0.2, 0.2, 0.3, -0.2], dtype=np.float32))
        if term or trunc:
            break
    img = env.render()
    assert img.shape == (400, 400, 3) and img.dtype == np.uint8
    # The drawing holds the path (grey), the track (blue) and the thrust arrows (vermilion).
    px = img.reshape(-1, 3).astype(int)
    for colour in ((153, 153, 153), (0, 114, 178), (213, 94, 0), (230, 159, 0)):
        assert (np.abs(px - colour).max(axis=1) <= 12).sum() >= 10, colour
    assert TrackEnv().render() is None


def test_normalized_actions_map_linearly_onto_the_physical_box():
    phys = TrackEnv("paper-circle", action="forces", action_scale="physical")
    norm = TrackEnv("paper-circle", action="forces")
    th = phys.scenario.thrusters
    assert phys.action_space.low[0] == np.float32(th.f_min)
    from bsrtrack.kernels.envstep import E_OUT
    phys.reset(seed=3)
    norm.reset(seed=3)
    f = np.array([0.3, 1.7, 1.0, 0.0])
    a = 2 * (f - th.f_min) / (th.f_max - th.f_min) - 1  # by hand
    r1 = phys.step(f)
    r2 = norm.step(a)
    np.testing.assert_array_equal(r1[0], r2[0])
    np.testing.assert_allclose(norm._a["W"][0, E_OUT:E_OUT + 4], f, atol=1e-15)


def _rollout(env, seed, n, actions=None):
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    out, rews = [obs], []
    for k in range(n):
        a = env.action_space.sample() if actions is None else actions[k]
        obs, r, term, trunc, _ = env.step(a)
        out.append(obs)
        rews.append(r)
        if term or trunc:
            break
    return np.array(out), np.array(rews)


def test_same_seed_same_episode_other_seed_other_episode():
    env = gym.make(ENV_ID, scenario="paper-circle",
                   overrides=["camera.noise=[0.003, 0.003, 0.005]", "camera.rate=25"])
    a1, r1 = _rollout(env, 7, 300)
    a2, r2 = _rollout(env, 7, 300)
    b1, _ = _rollout(env, 8, 300)
    np.testing.assert_array_equal(a1, a2)
    np.testing.assert_array_equal(r1, r2)
    assert np.abs(a1 - b1).max() > 1e-4
    assert a1.dtype == np.float32 and a1.shape[1] == len(OBS_NAMES)


@pytest.mark.parametrize("name,overrides", [
    ("paper-circle", []),
    ("paper-straight-los", ["camera.noise=[0.003, 0.003, 0.005]", "camera.latency=1",
                            "camera.rate=25", "propellers.time_constant=0.1",
                            "disturbance.current.gm_sigma=0.01"]),
    ("adrc-plus-circle", ["plant.m11=6.0"]),
])
def test_env_driven_by_adrc_equals_compiled_run(name, overrides):
    sc = bt.load_scenario(name, overrides + ["simulation.duration=60"])
    env = TrackEnv(sc, action="forces", action_scale="physical")
    ctrl = bt.ADRCController(sc.controller, sc.thrusters, period=sc.simulation.period)
    obs, info = env.reset(seed=5)
    ctrl.reset(info["pose"], info["reference"])
    states, rewards, done = [], [], False
    while not done:
        states.append(env.plant_state)
        forces = ctrl.step(info["t"], info["pose"], info["reference"])
        obs, r, term, trunc, info = env.step(forces)
        rewards.append(r)
        done = term or trunc
    res = bt.simulate(sc, seed=5)
    assert trunc and not term
    np.testing.assert_array_equal(np.array(states), res.trace[:, 1:7])
    # The reward is the documented function of the loop's own errors and the effort.
    fs, c = sc.thrusters.f_static, min(sc.thrusters.f_max - sc.thrusters.f_static,
                                       sc.thrusters.f_static - sc.thrusters.f_min)
    f = res.trace[:, [res.names.index(f"f{i}") for i in range(1, 5)]]
    expected = -(res["e_d"] + 0.1 * np.abs(res["e_theta"])
                 + 0.01 * np.abs(f - fs).sum(axis=1) / (4 * c))
    np.testing.assert_allclose(rewards, expected, rtol=1e-12, atol=1e-15)
    for key in ("ed_ss", "iae", "etheta_max", "effort"):
        assert info["metrics"][key] == res.metrics[key], key
    assert info["status"] == res.status and info["message"] == res.message


def test_wrench_actions_go_through_the_allocator():
    env = TrackEnv("paper-circle-as-printed", action="wrench", action_scale="physical")
    env.reset(seed=0)
    env.step(np.array([0.4, 0.011]))
    from bsrtrack.kernels.envstep import E_OUT
    # bsrtrack.thrusters.allocate(0.4, 0.011) by hand (README): [0.8, 1.2, 1.0, 1.0].
    np.testing.assert_allclose(env._a["W"][0, E_OUT:E_OUT + 4], [0.8, 1.2, 1.0, 1.0], atol=1e-12)
    env.step(np.array([4.0, 0.11]))  # outside the diamond: scaled by half onto it
    np.testing.assert_allclose(env._a["W"][0, E_OUT:E_OUT + 4], [0.0, 2.0, 1.0, 1.0], atol=1e-12)
    assert env.action_space.high[0] == pytest.approx(4.0) and env.action_space.high[1] == \
        pytest.approx(0.11)


def test_vector_env_robot_equals_single_env_with_its_seed():
    n, steps = 6, 250
    venv = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point",
                        scenario="paper-straight", overrides=["camera.noise=[0.002, 0.002, 0.004]"])
    assert isinstance(venv.unwrapped, TrackVectorEnv)
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (steps, n, 2)) * venv.single_action_space.high
    obs, _ = venv.reset(seed=100)
    traj = [obs]
    for k in range(steps):
        obs, *_ = venv.step(acts[k])
        traj.append(obs)
    assert venv.unwrapped.plant_states.shape == (n, 6)
    traj = np.array(traj)
    for i in (0, 3, 5):
        single = TrackEnv("paper-straight", overrides=["camera.noise=[0.002, 0.002, 0.004]"])
        ref, _ = _rollout(single, 100 + i, steps, acts[:, i])
        np.testing.assert_array_equal(traj[:, i], ref)


def test_vector_env_autoreset_next_step():
    n = 4
    venv = TrackVectorEnv(n, scenario="paper-circle", overrides=["simulation.duration=1.0"],
                          action_scale="physical")
    obs0, _ = venv.reset(seed=1)
    act = np.tile([0.2, 0.0], (n, 1))
    for k in range(50):
        obs, rew, term, trunc, info = venv.step(act)
        assert not term.any()
        assert trunc.all() == (k == 49)
    # Next step: every robot restarts (action ignored): first observation, reward 0, no flags.
    obs, rew, term, trunc, info = venv.step(act * 0 + 1e3)
    np.testing.assert_array_equal(obs, obs0)  # the ideal camera sees the same start pose
    assert (rew == 0).all() and not term.any() and not trunc.any()
    assert not info["_e_d"].any() and np.isnan(info["e_d"]).all()
    obs, rew, term, trunc, info = venv.step(act)
    assert info["_e_d"].all() and (rew < 0).all()
    # A lost robot terminates; the others go on.
    venv = TrackVectorEnv(2, scenario="paper-circle", lost_distance=1.05,
                          action_scale="physical")
    venv.reset(seed=0)
    _, _, term, trunc, _ = venv.step(np.array([[-4.0, 0.0], [0.4, 0.0]]))
    for _ in range(50):
        _, _, term, trunc, _ = venv.step(np.array([[-4.0, 0.0], [0.4, 0.0]]))
        if term[0]:
            break
    assert term[0] and not term[1] and not trunc.any()
    assert venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP


def test_bad_arguments_are_one_line_errors():
    with pytest.raises(bt.ConfigError, match="unknown scenario"):
        TrackEnv("no-such-scenario")
    with pytest.raises(bt.ConfigError, match="action must be one of"):
        TrackEnv(action="thrust")
    with pytest.raises(bt.ConfigError, match="action_scale must be one of"):
        TrackEnv(action_scale="newtons")
    with pytest.raises(bt.ConfigError, match="render_mode must be"):
        TrackEnv(render_mode="human")
    env = TrackEnv()
    with pytest.raises(bt.ConfigError, match="reset"):
        env.step(np.zeros(2))
    env.reset(seed=0)
    with pytest.raises(bt.ConfigError, match="2 finite numbers"):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(bt.ConfigError, match="seed"):
        env.reset(seed=-1)
    with pytest.raises(bt.ConfigError, match="num_envs"):
        TrackVectorEnv(0)


def test_vector_env_same_result_on_any_thread_count():
    runs = []
    for threads in (1, 2, 3):
        venv = TrackVectorEnv(37, scenario="paper-circle", threads=threads,
                              overrides=["simulation.duration=0.5", "camera.noise=[0.01, 0.01, 0.01]"])
        acts = np.random.default_rng(3).uniform(-1, 1, (60, 37, 2)) * venv.single_action_space.high
        out = [venv.reset(seed=9)[0]]
        for k in range(60):  # crosses two autoresets (25 steps per episode)
            out.append(venv.step(acts[k])[0])
        venv.close()
        runs.append(np.array(out))
    np.testing.assert_array_equal(runs[0], runs[1])
    np.testing.assert_array_equal(runs[0], runs[2])


def test_inverse_reward_with_velocity_term_is_the_documented_function():
    # The same ADRC-driven run as above, scored by the "inverse" reward with the velocity term:
    # 1 / (1 + w_d e_d + w_theta |e_theta| + w_vel |v - v_r|) - w_effort effort per period.
    sc = bt.load_scenario("paper-circle", ["simulation.duration=20"])
    w, w_vel = (10.0, 0.3, 0.05), 3.0
    env = TrackEnv(sc, action="forces", action_scale="physical", reward="inverse",
                   reward_weights=w, velocity_weight=w_vel)
    ctrl = bt.ADRCController(sc.controller, sc.thrusters, period=sc.simulation.period)
    obs, info = env.reset(seed=3)
    ctrl.reset(info["pose"], info["reference"])
    rewards, done = [], False
    while not done:
        obs, r, term, trunc, info = env.step(ctrl.step(info["t"], info["pose"],
                                                       info["reference"]))
        rewards.append(r)
        done = term or trunc
    res = bt.simulate(sc, seed=3)
    psi, u, v = res["psi"], res["u"], res["v"]
    ev = np.hypot(np.cos(psi) * u - np.sin(psi) * v - res["vxr"],
                  np.sin(psi) * u + np.cos(psi) * v - res["vyr"])
    fs, c = sc.thrusters.f_static, 1.0  # f in [0, 2], f_static 1: margin 1 N
    f = res.trace[:, [res.names.index(f"f{i}") for i in range(1, 5)]]
    cost = w[0] * res["e_d"] + w[1] * np.abs(res["e_theta"]) + w_vel * ev
    expected = 1.0 / (1.0 + cost) - w[2] * np.abs(f - fs).sum(axis=1) / (4 * c)
    np.testing.assert_allclose(rewards, expected, rtol=1e-12, atol=1e-15)
    assert (np.array(rewards) > 0).all()  # positive: ending early never pays


def test_repeat_holds_the_action_and_averages_the_reward():
    kw = dict(scenario="paper-circle", action="forces")
    one, three = TrackEnv(**kw), TrackEnv(repeat=3, **kw)
    one.reset(seed=4)
    three.reset(seed=4)
    rng = np.random.default_rng(1)
    for _ in range(5):
        a = rng.uniform(-1, 1, 4).astype(np.float32)
        rs = []
        for _ in range(3):
            obs1, r, _, _, info1 = one.step(a)
            rs.append(r)
        obs3, r3, _, _, info3 = three.step(a)
        np.testing.assert_array_equal(obs3, obs1)
        assert r3 == pytest.approx(np.mean(rs), rel=1e-12)
        assert info3["e_d"] == info1["e_d"] and info3["t"] == info1["t"]
    # The episode's end within a held action ends the step there (150 s = 7500 periods).
    short = TrackEnv(repeat=7, overrides=["simulation.duration=0.2"], **kw)  # 10 periods
    short.reset(seed=0)
    assert not any(short.step(np.zeros(4, np.float32))[2:4])
    _, _, term, trunc, info = short.step(np.zeros(4, np.float32))
    assert trunc and not term and info["t"] == pytest.approx(0.2)


def test_drawn_starts_follow_the_documented_distribution():
    from scipy import stats
    n, off, hd = 2000, 0.8, 2.0
    venv = TrackVectorEnv(n, scenario="paper-circle", start="drawn", start_offset=off,
                          start_heading=hd)
    venv.reset(seed=100)
    x = venv.plant_states
    ref0 = venv._s.ref[0]  # xr, yr, vxr, vyr, axr, ayr, psir, rr
    d = np.hypot(x[:, 0] - ref0[0], x[:, 1] - ref0[1])
    bearing = np.arctan2(x[:, 1] - ref0[1], x[:, 0] - ref0[0])
    dpsi = x[:, 2] - ref0[6]
    # Uniform distance in [0, off], bearing in [-pi, pi], heading in [-hd, hd].
    assert d.max() <= off and np.abs(dpsi).max() <= hd
    for sample, lo, width in ((d, 0.0, off), (bearing, -np.pi, 2 * np.pi), (dpsi, -hd, 2 * hd)):
        assert stats.kstest(sample, "uniform", args=(lo, width)).pvalue > 1e-3
    assert (x[:, 3:] == 0).all()  # the scenario's initial velocity
    # Robot i's start is TrackEnv's with seed 100 + i; other seeds, other starts.
    env = TrackEnv("paper-circle", start="drawn", start_offset=off, start_heading=hd)
    env.reset(seed=107)
    np.testing.assert_array_equal(env.plant_state, x[7])
    assert len(np.unique(x[:, 0])) == n
    # The default start is the scenario's initial pose, as before.
    env = TrackEnv("paper-circle")
    env.reset(seed=107)
    np.testing.assert_array_equal(env.plant_state, np.zeros(6))


def test_new_options_refuse_bad_values_in_one_line():
    from bsrtrack.errors import ConfigError
    for kw, msg in (({"reward": "quadratic"}, r"reward must be one of 'linear', 'inverse'"),
                    ({"start": "random"}, r"start must be one of 'scenario', 'drawn'"),
                    ({"start_heading": 4.0}, r"start_heading must be at most pi"),
                    ({"start_offset": -1.0}, r"start_offset must be"),
                    ({"repeat": 0}, r"repeat must be an integer from 1"),
                    ({"repeat": 2.5}, r"repeat"),
                    ({"velocity_weight": float("nan")}, r"velocity_weight must be")):
        with pytest.raises(ConfigError, match=msg) as err:
            TrackEnv(**kw)
        assert "\n" not in str(err.value)
    env = TrackVectorEnv(2, start="drawn")
    with pytest.raises(ConfigError, match="start_offset"):
        env._s.set_start(-0.5, 1.0)
    with pytest.raises(ConfigError, match="start='drawn'"):
        TrackVectorEnv(2)._s.set_start(0.5, 1.0)
