"""``bsrtrack/Track-v0``: one BSR following a scenario's reference, an agent as its controller."""

import math
from dataclasses import dataclass

import gymnasium
import numpy as np
from gymnasium import spaces

from .._validate import choice, fail, integer, length, nonnegative, positive
from ..config import build
from ..errors import ConfigError
from ..kernels import envstep as KE
from ..kernels import loop as L
from ..kernels import metrics as KM
from ..kernels.adrc import ESO_ZOH, eso_gains
from ..kernels.envstep import OBS_NAMES
from ..kernels.loop import SP_SS_START
from ..scenario import Scenario, load_scenario
from ..simulation import metrics_dict, planned_trajectory, run_status, scenario_vectors
from ..status import RunStatus

__all__ = ["TrackEnv", "EnvOptions", "OBS_NAMES", "ACTIONS", "ACTION_SCALES", "REWARDS",
           "STARTS", "obs_bounds", "env_options"]

#: Action modes: ``(tau_u, tau_r)`` through the allocator, or the four propeller forces.
ACTIONS = ("wrench", "forces")
#: ``"normalized"``: actions in [-1, 1], mapped linearly onto the physical box;
#: ``"physical"``: actions in newtons (and newton metres).
ACTION_SCALES = ("normalized", "physical")
#: Rewards of a period (`bsrtrack.kernels.envstep`): ``"linear"``, the negative
#: weighted cost; ``"inverse"``, ``1 / (1 + cost)`` less the effort term.
REWARDS = ("linear", "inverse")
#: Start of an episode: the scenario's initial state, or a pose drawn around the
#: reference's start (``start_offset``, ``start_heading``).
STARTS = ("scenario", "drawn")
_MAX_SEED = 2**63 - 1
#: Observation bounds by kind (values beyond them are clipped): offsets [m],
#: body velocities [m/s], heading rates [rad/s]; the heading error is in [-pi, pi].
OBS_LIMIT_M, OBS_LIMIT_MPS, OBS_LIMIT_RADPS = 20.0, 5.0, 10.0
_OBS_KIND = {"ex_body": "m", "ey_body": "m", "e_psi": "rad", "u_est": "mps", "v_est": "mps",
             "r_est": "radps", "ur_body": "mps", "vr_body": "mps", "r_ref": "radps",
             "ahead1_x": "m", "ahead1_y": "m", "ahead2_x": "m", "ahead2_y": "m"}


def obs_bounds(lost_distance=2.0):
    """Upper bounds of the observation (float32, ``OBS_NAMES`` order); the lower are their
    negatives.  Offsets: ``max(OBS_LIMIT_M, 2 lost_distance)`` [m]."""
    lim = {"m": max(OBS_LIMIT_M, 2.0 * float(lost_distance)), "rad": np.pi,
           "mps": OBS_LIMIT_MPS, "radps": OBS_LIMIT_RADPS}
    return np.array([lim[_OBS_KIND[n]] for n in OBS_NAMES], dtype=np.float32)


@dataclass(frozen=True)
class EnvOptions:
    """The options of `TrackEnv` and `TrackVectorEnv`, read like a scenario's table.

    `bsrtrack.config.build` checks them: a wrong key or type gives the one-line
    error of a scenario (``unknown key env.colour; valid keys of env: ...``).

    Attributes
    ----------
    action : {"wrench", "forces"}
        ``(tau_u, tau_r)`` through the allocator, or the four propeller forces.
    action_scale : {"normalized", "physical"}
        Actions in [-1, 1] mapped linearly onto the physical box, or in
        newtons (and newton metres).
    reward_weights : tuple
        Weights of e_d [1/m], |e_theta| [1/rad] and the control effort [-] in the
        reward (3 numbers >= 0).
    reward : {"linear", "inverse"}
        With ``cost = w_d e_d + w_theta |e_theta| + w_vel |v - v_r|``:
        ``"linear"``: ``-(cost + w_effort effort)`` per period; ``"inverse"``:
        ``1 / (1 + cost) - w_effort effort``, positive while the effort term is small, so that an agent never
        gains by ending its episode early (with ``"linear"`` getting lost ends
        the stream of negative rewards).
    start : {"scenario", "drawn"}
        ``"scenario"``: every episode starts from the scenario's ``initial``
        state; ``"drawn"``: from a pose drawn per episode (from its seed) around
        the reference's start: at a distance ``U[0, start_offset]`` in a uniform
        bearing, heading the path heading plus ``U[-start_heading,
        start_heading]``, at the scenario's initial velocity.
    start_offset : float
        Largest distance of a drawn start from the reference's start [m] (>= 0).
    start_heading : float
        Largest heading of a drawn start off the path heading [rad] (0 to pi).
    repeat : int
        Control periods one action is held for (>= 1): a step of the agent is
        ``repeat`` periods (it ends early with the episode), its reward their mean,
        ``e_d`` and ``e_theta`` the last period's.
    velocity_weight : float
        Weight ``w_vel`` [s/m] of the velocity error ``|v - v_r|`` (the robot's
        velocity less the reference's, world frame) added to the cost of both
        rewards (>= 0; 0 leaves it out).  The surge is barely damped (d11), so
        exploration noise makes the robot drift; this term scores the drift at
        once, where the position error shows it seconds later.
    lost_distance : float
        An episode terminates when the robot is farther than this from the reference [m].
    observer_bandwidth : float
        Bandwidth of the kinematic velocity observer [rad/s].
    lookahead : tuple
        Times ahead of the two reference points in the observation [s] (2 numbers >= 0).
    """

    action: str = "wrench"
    action_scale: str = "normalized"
    reward_weights: tuple = (1.0, 0.1, 0.01)
    lost_distance: float = 2.0
    observer_bandwidth: float = 8.0
    lookahead: tuple = (1.0, 2.0)
    reward: str = "linear"
    start: str = "scenario"
    start_offset: float = 1.0
    start_heading: float = math.pi
    repeat: int = 1
    velocity_weight: float = 0.0

    def __post_init__(self):
        choice(self, "action", ACTIONS)
        choice(self, "action_scale", ACTION_SCALES)
        choice(self, "reward", REWARDS)
        choice(self, "start", STARTS)
        nonnegative(self, "start_offset", "start_heading")
        integer(self, "repeat", 1, 1000)
        nonnegative(self, "velocity_weight")
        if self.start_heading > math.pi:
            fail(self, "start_heading", "must be at most pi (any heading)", self.start_heading)
        length(self, "reward_weights", 3, "3 numbers >= 0 (e_d, e_theta, effort)")
        length(self, "lookahead", 2, "2 times >= 0 s")
        for name in ("reward_weights", "lookahead"):
            if not all(math.isfinite(v) and v >= 0 for v in getattr(self, name)):
                fail(self, name, "must be numbers >= 0", getattr(self, name))
        positive(self, "lost_distance", "observer_bandwidth")


def env_options(**given):
    """`EnvOptions` from keyword arguments (one line naming a wrong key or value)."""
    return build(EnvOptions, given, "env")


class _Setup:
    """A scenario turned into the vectors of ``bsrtrack.kernels.envstep``, and the spaces."""

    def __init__(self, scenario, overrides, options):
        if not isinstance(scenario, Scenario):
            scenario = load_scenario(scenario, overrides)
        elif overrides:
            raise ConfigError("overrides apply to a scenario name or path; pass the Scenario "
                              "already modified, or its name with overrides")
        action, action_scale = options.action, options.action_scale
        w, lost_distance = options.reward_weights, options.lost_distance
        observer_bandwidth, lookahead = options.observer_bandwidth, options.lookahead
        self.scenario = scenario
        s = scenario.simulation
        h = s.period
        ahead = [int(round(a * s.control_rate)) for a in lookahead]
        # Rows past the end: the observation after the last period, and the look-ahead.
        t = np.arange(s.n_steps + max(ahead) + 1) * h
        # The shaped path when the scenario's is infeasible, as in every simulation.
        self.ref = np.ascontiguousarray(planned_trajectory(scenario)[0].table(t))
        self.v = scenario_vectors(scenario, record_every=0, reference=self.ref)
        self.ep = KE.ENV_PARAMS.pack({
            "lost_distance": lost_distance, "w_d": w[0], "w_theta": w[1], "w_effort": w[2],
            "mode": KE.MODE_WRENCH if action == "wrench" else KE.MODE_FORCES,
            "l": eso_gains(float(observer_bandwidth), h, ESO_ZOH),
            "ahead1": ahead[0], "ahead2": ahead[1], "n_steps": s.n_steps,
            "reward": {"linear": KE.REWARD_LINEAR, "inverse": KE.REWARD_INVERSE}[options.reward],
            "start": {"scenario": KE.START_SCENARIO, "drawn": KE.START_DRAWN}[options.start],
            "start_offset": options.start_offset, "start_heading": options.start_heading,
            "repeat": options.repeat, "w_vel": options.velocity_weight})
        self.action = action
        th = scenario.thrusters
        c = min(th.f_max - th.f_static, th.f_static - th.f_min)
        if action == "wrench":
            lo, hi = -np.array([4 * c, 4 * c * th.a]), np.array([4 * c, 4 * c * th.a])
        else:
            lo, hi = np.full(4, th.f_min), np.full(4, th.f_max)
        # physical = offset + gain * action: the identity, or [-1, 1] onto [lo, hi].
        if action_scale == "normalized":
            self.gain, self.offset = (hi - lo) / 2, (hi + lo) / 2
            self.action_space = spaces.Box(-1.0, 1.0, shape=lo.shape, dtype=np.float32)
        else:
            self.gain, self.offset = np.ones_like(hi), np.zeros_like(hi)
            self.action_space = spaces.Box(lo.astype(np.float32), hi.astype(np.float32),
                                           dtype=np.float32)
        self.physical_low, self.physical_high = lo, hi
        self.action_scale = action_scale
        self.obs_high = obs_bounds(lost_distance)
        self.obs_low = -self.obs_high
        self.observation_space = spaces.Box(self.obs_low, self.obs_high, dtype=np.float32)

    def set_start(self, offset, heading):
        """Change the drawn start's largest offset [m] and heading [rad] (a curriculum),
        validated as `EnvOptions` validates them; episodes that start later use them."""
        if self.ep[KE.EP_START] != KE.START_DRAWN:
            raise ConfigError("set_start needs start='drawn'")
        opts = env_options(start="drawn", start_offset=offset, start_heading=heading)
        self.ep[KE.EP_START_OFFSET] = opts.start_offset
        self.ep[KE.EP_START_HEADING] = opts.start_heading

    def arrays(self, n):
        """Work, keys and output arrays for ``n`` robots."""
        return dict(W=np.zeros((n, KE.N_ENV_WORK)), keys=np.zeros((n, 3), dtype=np.uint64),
                    obs=np.zeros((n, KE.N_OBS), dtype=np.float32), rew=np.zeros(n),
                    term=np.zeros(n, dtype=np.bool_), trunc=np.zeros(n, dtype=np.bool_),
                    ed=np.zeros(n), eth=np.zeros(n), reset=np.zeros(n, dtype=np.bool_),
                    seeds=np.zeros(n, dtype=np.int64))

    def physical(self, act, out):
        """Actions ``act`` (the action space's units) in newtons into ``out`` (float64)."""
        np.multiply(act, self.gain, out=out)
        out += self.offset

    def step(self, a, act, lo=0, hi=None):
        """Step (or reset, where ``a["reset"]``) robots ``lo .. hi-1`` in compiled code
        (``act`` in newtons); observations clipped to the observation space."""
        v = self.v
        hi = a["W"].shape[0] if hi is None else hi
        KE.env_step(lo, hi, a["W"], a["keys"], act,
                    a["reset"], a["seeds"], v.x0, v.plant, v.thrusters, v.disturbance, v.camera,
                    v.propellers, self.ref, v.sim, self.ep, a["obs"], a["rew"], a["term"],
                    a["trunc"], a["ed"], a["eth"])
        np.clip(a["obs"][lo:hi], self.obs_low, self.obs_high, out=a["obs"][lo:hi])

    def episode_end(self, a, i, term, trunc):
        """``(status, message, metrics)`` of robot ``i``'s episode that has just ended,
        as `bsrtrack.simulate` reports them (``"lost"`` also for ``lost_distance``)."""
        h = self.scenario.simulation.period
        met = np.zeros(KM.N_MET)
        met[KM.M_DIVERGED_T] = np.nan
        W = a["W"]
        k = int(W[i, KE.E_K])
        KM.metrics_finalize(W[i, KE.E_ACC:KE.E_ACC + KM.N_ACC], met, k,
                            int(self.v.sim[SP_SS_START]), h)
        code = int(W[i, KE.E_CODE])
        if code == KE.OUTCOME_LOST:
            status, message = RunStatus.LOST, (f"lost: farther than lost_distance = "
                                       f"{self.ep[KE.EP_LOST]:g} m at t = {k * h:.2f} s")
        else:
            if term:
                met[KM.M_DIVERGED_T] = k * h
            status, message = run_status(L.OUTCOME_COMPLETED if trunc else code, met,
                                         self.scenario.simulation)
        return status, message, metrics_dict(met, self.scenario, status)


def _check_seed(seed):
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not (
            0 <= seed <= _MAX_SEED):
        raise ConfigError(f"seed must be an integer from 0 to 2**63 - 1, got {seed!r}")
    return int(seed)


class TrackEnv(gymnasium.Env):
    """One BSR tracking a scenario's reference: the agent is the controller.

    The plant, allocator, propellers, disturbances, camera and reference are
    the scenario's (every option: ``gymnasium.make("bsrtrack/Track-v0",
    scenario="paper-circle", overrides=["camera.noise=[0.003, 0.003,
    0.005]"])``), run by the simulator's own kernels; a step is one control
    period (20 ms at 50 Hz).

    Parameters
    ----------
    scenario : str, Path or Scenario
        A shipped name, a TOML path, or a `bsrtrack.Scenario`.
    overrides : list of str, optional
        ``KEY=VALUE`` strings, as ``bsrtrack run --set``.
    action : {"wrench", "forces"}
        ``"wrench"``: ``(tau_u [N], tau_r [N m])`` within ``|tau_u| <= 4c``,
        ``|tau_r| <= 4ca`` (``c = min(f_max - f_static, f_static - f_min)``),
        scaled onto the feasible set ``|tau_u| + |tau_r|/a <= 4c`` by the
        allocator as eq. (8) does; ``"forces"``: the four propeller forces
        [N], clipped to ``[f_min, f_max]``.
    action_scale : {"normalized", "physical"}
        ``"normalized"`` (default): the action space is ``[-1, 1]`` (float32)
        in each component, mapped linearly onto the box above (wrench:
        ``tau = a * (4c, 4ca)``; forces: ``f = f_min + (a + 1)(f_max - f_min)/2``),
        which is what Stable-Baselines3 and Gymnasium's checkers ask for;
        ``"physical"``: the box itself, in newtons and newton metres (float32
        bounds; the action is used as float64).
    reward_weights : 3 floats
        ``(w_d [1/m], w_theta [1/rad], w_effort)``: the reward of period k is
        ``-(w_d e_d + w_theta |e_theta| + w_effort effort)`` with the loop's
        errors at the start of the period (true state; ``e_theta`` against
        the path heading) and ``effort = sum |f_i - f_static| / (4c)`` in
        [0, 1] (0: propellers at rest thrust).
    lost_distance : float
        The episode terminates when the robot is farther than this from the
        reference [m], or diverges by the simulator's rule (a non-finite
        state, ``simulation.diverge_distance`` or ``diverge_speed``).  It is
        truncated at the scenario's duration.
    observer_bandwidth : float
        Bandwidth of the kinematic observer that estimates the velocities
        from camera poses [rad/s] (a linear ESO with no input model).
    lookahead : 2 floats
        Times ahead of the two reference points in the observation [s].
    render_mode : {None, "rgb_array"}
        ``"rgb_array"``: `render` returns the scene as an RGB image.
    **options
        ``reward`` (``"linear"``, the reward above, or ``"inverse"``),
        ``velocity_weight``, ``start`` (``"scenario"`` or ``"drawn"``),
        ``start_offset``, ``start_heading`` and ``repeat``: see `EnvOptions`.

    Notes
    -----
    Observation (``OBS_NAMES``, float32): in the body frame of the measured
    heading, the reference point's offset [m], the heading error [rad], the
    estimated body velocities ``u, v`` [m/s] and ``r`` [rad/s], the reference
    velocity [m/s] and heading rate [rad/s], and the offsets of the two
    reference points ahead [m].  Bounds (`obs_bounds`; values beyond them are
    clipped): offsets ``+-max(20, 2 lost_distance)`` m, heading error ``+-pi``,
    velocities ``+-5`` m/s, rates ``+-10`` rad/s.  ``info`` holds what a classical controller
    needs: the camera ``pose``, the ``reference`` row and ``t``; after a
    step also ``e_d`` and ``e_theta`` of that period, and at the end of an
    episode its ``status``, ``message`` and ``metrics`` (as `bsrtrack.simulate`
    reports them; ``"lost"`` also when ``lost_distance`` ended it).

    Seeding: ``reset(seed=s)`` runs the scenario's random streams with seed
    ``s``, so the episode equals ``simulate(scenario, seed=s)`` driven by
    the same forces; later resets without a seed draw their seeds from the
    generator ``s`` seeded.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, scenario="paper-circle", overrides=None, action="wrench",
                 reward_weights=(1.0, 0.1, 0.01), lost_distance=2.0, observer_bandwidth=8.0,
                 lookahead=(1.0, 2.0), render_mode=None, action_scale="normalized", **unknown):
        if render_mode not in (None, "rgb_array"):
            raise ConfigError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self._s = _Setup(scenario, overrides, env_options(
            action=action, reward_weights=reward_weights, lost_distance=lost_distance,
            observer_bandwidth=observer_bandwidth, lookahead=lookahead,
            action_scale=action_scale, **unknown))
        self.render_mode = render_mode
        self._renderer = None
        if render_mode == "rgb_array":
            from .render import Renderer
            self._renderer = Renderer(self._s)
        self.metadata = {**self.metadata,
                         "render_fps": int(round(self._s.scenario.simulation.control_rate))}
        self.scenario = self._s.scenario
        self.observation_space = self._s.observation_space
        self.action_space = self._s.action_space
        self._a = self._s.arrays(1)
        self._act = np.zeros((1, self.action_space.shape[0]))
        self._done = True
        self._h = self.scenario.simulation.period

    @property
    def plant_state(self):
        """The true state ``[x, y, psi, u, v, r]`` now (privileged: not in the observation)."""
        return self._a["W"][0, KE.E_X:KE.E_X + 6].copy()

    def _info(self, step):
        W = self._a["W"]
        k = int(W[0, KE.E_K])
        info = {"pose": W[0, KE.E_POSE:KE.E_POSE + 3].copy(), "reference": self._s.ref[k].copy(),
                "t": k * self._h}
        if step:
            info["e_d"], info["e_theta"] = float(self._a["ed"][0]), float(self._a["eth"][0])
        return info

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            seed = _check_seed(seed)
        super().reset(seed=seed)
        episode_seed = seed if seed is not None else int(self.np_random.integers(0, _MAX_SEED))
        a = self._a
        a["reset"][0] = True
        a["seeds"][0] = episode_seed
        self._s.step(a, self._act)
        a["reset"][0] = False
        self._done = False
        if self._renderer is not None:
            self._renderer.start(self.plant_state, a["W"][0, KE.E_FA:KE.E_FA + 4])
        return a["obs"][0].copy(), self._info(False)

    def step(self, action):
        if self._done:
            raise ConfigError("the episode has ended (or never started): call reset() first")
        act = np.asarray(action, dtype=np.float64)
        if act.shape != self.action_space.shape or not np.isfinite(act).all():
            raise ConfigError(f"action must be {self.action_space.shape[0]} finite numbers "
                              f"({self._s.action}), got {action!r}")
        self._s.physical(act, self._act[0])
        a = self._a
        self._s.step(a, self._act)
        term, trunc = bool(a["term"][0]), bool(a["trunc"][0])
        info = self._info(True)
        if term or trunc:
            self._done = True
            info["status"], info["message"], info["metrics"] = self._s.episode_end(
                a, 0, term, trunc)
        if self._renderer is not None:
            self._renderer.record(self.plant_state, a["W"][0, KE.E_FA:KE.E_FA + 4])
        return a["obs"][0].copy(), float(a["rew"][0]), term, trunc, info

    def render(self):
        """``render_mode="rgb_array"``: the scene now as an RGB image (uint8, H x W x 3):
        the path, the robot's track, the robot with its heading, the reference point and
        the four propeller thrusts (`bsrtrack.gym.render`); None otherwise."""
        if self._renderer is None:
            return None
        return self._renderer.draw(self._a["W"][0, KE.E_K])

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
