"""The compiled vector environment: N robots of ``bsrtrack/Track-v0`` stepped in one call."""

from concurrent.futures import ThreadPoolExecutor

import numba
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..errors import ConfigError
from ..kernels import envstep as KE
from .env import _MAX_SEED, _check_seed, _Setup, env_options

__all__ = ["TrackVectorEnv"]


class TrackVectorEnv(VectorEnv):
    """``num_envs`` robots of `bsrtrack.gym.TrackEnv` in compiled code, on all threads.

    Same parameters as `TrackEnv` (``render_mode`` None only) plus ``num_envs`` and
    ``copy``; every
    robot runs the same scenario with its own random streams.  Gymnasium's
    ``VectorEnv`` API with next-step autoreset: the step after a robot's
    episode ends resets it (its action is ignored) and returns its first
    observation with reward 0 and neither flag set.

    Seeding: ``reset(seed=s)`` starts robot ``i`` with seed ``s + i`` (the
    episode of ``TrackEnv.reset(seed=s + i)`` and of ``simulate(scenario,
    seed=s + i)``); later episodes draw their seeds from the generator ``s``
    seeded, in robot order.

    ``infos`` holds ``e_d`` and ``e_theta`` of the period (NaN for a robot
    that was reset), with Gymnasium's ``_e_d`` / ``_e_theta`` masks.
    ``copy=False`` returns the environment's own observation array (valid
    until the next call) instead of a copy.

    ``threads`` (default: numba's thread count) splits the robots into that
    many blocks, stepped in parallel by the calling thread and a pool of
    ``threads - 1`` (the compiled step releases the GIL).  Threads that
    wait block rather than spin, so cores shared with other work (a
    learner, other jobs) slow a step down no more than they must.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs=1024, scenario="paper-circle", overrides=None, action="wrench",
                 reward_weights=(1.0, 0.1, 0.01), lost_distance=2.0, observer_bandwidth=8.0,
                 lookahead=(1.0, 2.0), copy=True, threads=None, render_mode=None,
                 action_scale="normalized", **unknown):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or \
                num_envs < 1:
            raise ConfigError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if render_mode is not None:
            raise ConfigError(f"render_mode: none is available, got {render_mode!r}")
        self._s = _Setup(scenario, overrides, env_options(
            action=action, reward_weights=reward_weights, lost_distance=lost_distance,
            observer_bandwidth=observer_bandwidth, lookahead=lookahead,
            action_scale=action_scale, **unknown))
        self.scenario = self._s.scenario
        self.num_envs = int(num_envs)
        self.single_observation_space = self._s.observation_space
        self.single_action_space = self._s.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._a = self._s.arrays(self.num_envs)
        self._autoreset = np.zeros(self.num_envs, dtype=np.bool_)
        self._act = np.zeros((self.num_envs, self.single_action_space.shape[0]))
        self._copy = copy
        if threads is not None and (isinstance(threads, bool) or not isinstance(
                threads, (int, np.integer)) or threads < 1):
            raise ConfigError(f"threads must be an integer >= 1, got {threads!r}")
        self._threads = threads
        self._pool, self._pool_size = None, 0
        self._started = False

    def _run(self, act):
        n = self.num_envs
        blocks = min(self._threads or numba.get_num_threads(), n)
        if blocks == 1:
            self._s.step(self._a, act)
            return
        if self._pool is None or self._pool_size != blocks - 1:
            self.close_extras()
            self._pool = ThreadPoolExecutor(blocks - 1, thread_name_prefix="bsrtrack-env")
            self._pool_size = blocks - 1
        # Block 0 on this thread, the others on the pool; the kernel releases the GIL.
        bounds = [b * n // blocks for b in range(blocks + 1)]
        jobs = [self._pool.submit(self._s.step, self._a, act, bounds[b], bounds[b + 1])
                for b in range(1, blocks)]
        self._s.step(self._a, act, bounds[0], bounds[1])
        for job in jobs:
            job.result()

    def close_extras(self, **kwargs):
        """Stop the stepping threads."""
        if getattr(self, "_pool", None) is not None:
            self._pool.shutdown()
            self._pool = None

    @property
    def plant_states(self):
        """True states of the robots now, shape (num_envs, 6) (privileged information)."""
        return self._a["W"][:, KE.E_X:KE.E_X + 6].copy()

    def _out(self, arr):
        return arr.copy() if self._copy else arr

    def reset(self, *, seed=None, options=None):
        if seed is None:
            self._np_random, _ = seeding.np_random()
            seeds = self._np_random.integers(0, _MAX_SEED, size=self.num_envs)
        elif isinstance(seed, (list, tuple, np.ndarray)):
            if len(seed) != self.num_envs:
                raise ConfigError(f"seed: {len(seed)} seeds for {self.num_envs} robots")
            seeds = np.array([_check_seed(s) for s in seed], dtype=np.int64)
            self._np_random, _ = seeding.np_random(int(seeds[0]))
        else:
            seed = _check_seed(seed)
            if seed + self.num_envs - 1 > _MAX_SEED:
                raise ConfigError(f"seed + num_envs must stay below 2**63, got {seed}")
            seeds = seed + np.arange(self.num_envs, dtype=np.int64)
            self._np_random, _ = seeding.np_random(seed)
        a = self._a
        a["reset"][:] = True
        a["seeds"][:] = seeds
        self._run(self._act)
        a["reset"][:] = False
        self._autoreset[:] = False
        self._started = True
        return self._out(a["obs"]), {}

    def step(self, actions):
        if not self._started:
            raise ConfigError("call reset() before step()")
        act = np.asarray(actions, dtype=np.float64)
        if act.shape != self._act.shape:
            raise ConfigError(f"actions must have shape {self._act.shape}, got {act.shape}")
        if not np.isfinite(act).all():
            raise ConfigError("actions must be finite numbers")
        self._s.physical(act, self._act)
        a = self._a
        a["reset"][:] = self._autoreset
        n_new = int(self._autoreset.sum())
        if n_new:
            a["seeds"][self._autoreset] = self._np_random.integers(0, _MAX_SEED, size=n_new)
        self._run(self._act)
        np.logical_or(a["term"], a["trunc"], out=self._autoreset)
        infos = {"e_d": a["ed"].copy(), "e_theta": a["eth"].copy()}
        valid = ~a["reset"]
        infos["_e_d"], infos["_e_theta"] = valid, valid.copy()
        return (self._out(a["obs"]), self._out(a["rew"]), self._out(a["term"]),
                self._out(a["trunc"]), infos)
