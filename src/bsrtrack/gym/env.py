"""``bsrtrack/Track-v0``: one BSR following a scenario's reference, an agent as its controller."""

import math

import gymnasium
import numpy as np
from gymnasium import spaces

from ..errors import ConfigError
from ..kernels import envstep as KE
from ..kernels import loop as L
from ..kernels import metrics as KM
from ..kernels.adrc import ESO_ZOH, eso_gains
from ..kernels.envstep import OBS_NAMES
from ..kernels.loop import SP_SS_START
from ..scenario import Scenario, load_scenario
from ..simulation import metrics_dict, planned_trajectory, run_status, scenario_vectors

__all__ = ["TrackEnv", "OBS_NAMES", "ACTIONS"]

#: Action modes: ``(tau_u, tau_r)`` through the allocator, or the four propeller forces.
ACTIONS = ("wrench", "forces")
_MAX_SEED = 2**63 - 1


class _Setup:
    """A scenario turned into the vectors of ``bsrtrack.kernels.envstep``, and the spaces."""

    def __init__(self, scenario, overrides, action, reward_weights, lost_distance,
                 observer_bandwidth, lookahead):
        if not isinstance(scenario, Scenario):
            scenario = load_scenario(scenario, overrides)
        elif overrides:
            raise ConfigError("overrides apply to a scenario name or path; pass the Scenario "
                              "already modified, or its name with overrides")
        if action not in ACTIONS:
            raise ConfigError(f"action must be one of {', '.join(map(repr, ACTIONS))}, "
                              f"got {action!r}")
        w = tuple(float(v) for v in reward_weights)
        if len(w) != 3 or not all(math.isfinite(v) and v >= 0 for v in w):
            raise ConfigError(f"reward_weights must be 3 numbers >= 0 (e_d, e_theta, effort), "
                              f"got {reward_weights!r}")
        if not (lost_distance > 0 and math.isfinite(lost_distance)):
            raise ConfigError(f"lost_distance must be > 0 m, got {lost_distance!r}")
        if not (observer_bandwidth > 0 and math.isfinite(observer_bandwidth)):
            raise ConfigError(f"observer_bandwidth must be > 0 rad/s, got {observer_bandwidth!r}")
        if len(lookahead) != 2 or min(lookahead) < 0:
            raise ConfigError(f"lookahead must be 2 times >= 0 s, got {lookahead!r}")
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
            "ahead1": ahead[0], "ahead2": ahead[1], "n_steps": s.n_steps})
        self.action = action
        th = scenario.thrusters
        c = min(th.f_max - th.f_static, th.f_static - th.f_min)
        if action == "wrench":
            hi = np.array([4 * c, 4 * c * th.a])
            self.action_space = spaces.Box(-hi, hi, dtype=np.float64)
        else:
            self.action_space = spaces.Box(th.f_min, th.f_max, shape=(4,), dtype=np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(KE.N_OBS,), dtype=np.float32)

    def arrays(self, n):
        """Work, keys and output arrays for ``n`` robots."""
        return dict(W=np.zeros((n, KE.N_ENV_WORK)), keys=np.zeros((n, 3), dtype=np.uint64),
                    obs=np.zeros((n, KE.N_OBS), dtype=np.float32), rew=np.zeros(n),
                    term=np.zeros(n, dtype=np.bool_), trunc=np.zeros(n, dtype=np.bool_),
                    ed=np.zeros(n), eth=np.zeros(n), reset=np.zeros(n, dtype=np.bool_),
                    seeds=np.zeros(n, dtype=np.int64))

    def step(self, a, act, lo=0, hi=None):
        """Step (or reset, where ``a["reset"]``) robots ``lo .. hi-1`` in compiled code."""
        v = self.v
        KE.env_step(lo, a["W"].shape[0] if hi is None else hi, a["W"], a["keys"], act,
                    a["reset"], a["seeds"], v.x0, v.plant, v.thrusters, v.disturbance, v.camera,
                    v.propellers, self.ref, v.sim, self.ep, a["obs"], a["rew"], a["term"],
                    a["trunc"], a["ed"], a["eth"])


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

    Notes
    -----
    Observation (``OBS_NAMES``, float32): in the body frame of the measured
    heading, the reference point's offset [m], the heading error [rad], the
    estimated body velocities ``u, v`` [m/s] and ``r`` [rad/s], the reference
    velocity [m/s] and heading rate [rad/s], and the offsets of the two
    reference points ahead [m].  ``info`` holds what a classical controller
    needs: the camera ``pose``, the ``reference`` row and ``t``; after a
    step also ``e_d`` and ``e_theta`` of that period, and at the end of an
    episode its ``status``, ``message`` and ``metrics`` (as `bsrtrack.simulate`
    reports them; ``"lost"`` also when ``lost_distance`` ended it).

    Seeding: ``reset(seed=s)`` runs the scenario's random streams with seed
    ``s``, so the episode equals ``simulate(scenario, seed=s)`` driven by
    the same forces; later resets without a seed draw their seeds from the
    generator ``s`` seeded.
    """

    metadata = {"render_modes": []}

    def __init__(self, scenario="paper-circle", overrides=None, action="wrench",
                 reward_weights=(1.0, 0.1, 0.01), lost_distance=2.0, observer_bandwidth=8.0,
                 lookahead=(1.0, 2.0), render_mode=None):
        if render_mode is not None:
            raise ConfigError(f"render_mode: none is available, got {render_mode!r}")
        self._s = _Setup(scenario, overrides, action, reward_weights, lost_distance,
                         observer_bandwidth, lookahead)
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
        return a["obs"][0].copy(), self._info(False)

    def step(self, action):
        if self._done:
            raise ConfigError("the episode has ended (or never started): call reset() first")
        act = np.asarray(action, dtype=np.float64)
        if act.shape != self.action_space.shape or not np.isfinite(act).all():
            raise ConfigError(f"action must be {self.action_space.shape[0]} finite numbers "
                              f"({self._s.action}), got {action!r}")
        self._act[0] = act
        a = self._a
        self._s.step(a, self._act)
        term, trunc = bool(a["term"][0]), bool(a["trunc"][0])
        info = self._info(True)
        if term or trunc:
            self._done = True
            met = np.zeros(KM.N_MET)
            met[KM.M_DIVERGED_T] = np.nan
            W = a["W"]
            k = int(W[0, KE.E_K])
            KM.metrics_finalize(W[0, KE.E_ACC:KE.E_ACC + KM.N_ACC], met, k,
                                int(self._s.v.sim[SP_SS_START]), self._h)
            code = int(W[0, KE.E_CODE])
            if code == KE.OUTCOME_LOST:
                status, message = "lost", (f"lost: farther than lost_distance = "
                                           f"{self._s.ep[KE.EP_LOST]:g} m at t = {k * self._h:.2f} s")
            else:
                if term:
                    met[KM.M_DIVERGED_T] = k * self._h
                status, message = run_status(L.OUTCOME_COMPLETED if trunc else code, met,
                                             self.scenario.simulation)
            info["status"], info["message"] = status, message
            info["metrics"] = metrics_dict(met, self.scenario, status)
        return a["obs"][0].copy(), float(a["rew"][0]), term, trunc, info
