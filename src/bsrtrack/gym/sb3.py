"""A Stable-Baselines3 ``VecEnv`` over the compiled `TrackVectorEnv` (``pip install
"bsrtrack[rl]"``).

Stable-Baselines3 resets a finished environment on the step that finished it
and hands back the last observation as ``info["terminal_observation"]``;
Gymnasium's vector API (what `TrackVectorEnv` follows) resets it on the next
step instead.  `TrackSB3VecEnv` steps every robot in one compiled call and
then resets, one by one, the robots whose episode has just ended, so that it
returns exactly what SB3's ``DummyVecEnv`` over the same `TrackEnv` robots
returns, transition for transition:

- ``reset()`` after ``seed(s)`` starts robot ``i`` with seed ``s + i``;
  later episodes of robot ``i`` draw their seeds as ``TrackEnv`` does (from
  the generator its first seed seeded);
- ``step`` returns float32 observations and rewards, ``dones = terminated |
  truncated``, and per robot ``info`` with ``e_d``, ``e_theta`` and
  ``TimeLimit.truncated``; at the end of an episode also
  ``terminal_observation``, ``status``, ``message`` and ``metrics``.

``info`` leaves out ``TrackEnv``'s ``pose``, ``reference`` and ``t``
(per-robot arrays that would cost more than the step itself); they are the
camera poses (`poses`), the reference table and the control period.
"""

import numpy as np
from gymnasium.utils import seeding
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from ..errors import ConfigError
from ..kernels import envstep as KE
from .env import _MAX_SEED, _check_seed
from .vector import TrackVectorEnv

__all__ = ["TrackSB3VecEnv"]


class TrackSB3VecEnv(VecEnv):
    """``num_envs`` robots of ``bsrtrack/Track-v0`` as a Stable-Baselines3 ``VecEnv``.

    Parameters
    ----------
    num_envs : int
    **kwargs
        `TrackVectorEnv`'s (scenario, overrides, action, action_scale,
        reward_weights, lost_distance, observer_bandwidth, lookahead, threads).
    """

    def __init__(self, num_envs=64, **kwargs):
        if kwargs.get("render_mode") is not None:
            raise ConfigError("render_mode: TrackSB3VecEnv does not render; render a TrackEnv")
        kwargs.pop("render_mode", None)
        self._v = TrackVectorEnv(num_envs, copy=False, **kwargs)
        self.scenario = self._v.scenario
        self.render_mode = None
        super().__init__(self._v.num_envs, self._v.single_observation_space,
                         self._v.single_action_space)
        n, dim = self.num_envs, self.action_space.shape[0]
        self._act = np.zeros((n, dim))
        self._actions = None
        self._rngs = [None] * n
        self._started = False

    # --- SB3's VecEnv API ---------------------------------------------------------

    def reset(self):
        v, a = self._v, self._v._a
        seeds = []
        for i, s in enumerate(self._seeds):
            if s is None:
                rng = seeding.np_random()[0]
                s = int(rng.integers(0, _MAX_SEED))
            else:
                s = _check_seed(s)
                rng = seeding.np_random(s)[0]
            self._rngs[i] = rng
            seeds.append(s)
        a["reset"][:] = True
        a["seeds"][:] = seeds
        v._run(self._act)
        a["reset"][:] = False
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._started = True
        return a["obs"].copy()

    def step_async(self, actions):
        self._actions = actions

    def step_wait(self):
        if not self._started:
            raise ConfigError("call reset() before step()")
        act = np.asarray(self._actions, dtype=np.float64)
        if act.shape != self._act.shape or not np.isfinite(act).all():
            raise ConfigError(f"actions must be finite numbers of shape {self._act.shape}, "
                              f"got {np.shape(self._actions)}")
        v, a, s = self._v, self._v._a, self._v._s
        s.physical(act, self._act)
        v._run(self._act)
        obs = a["obs"].copy()
        rews = a["rew"].astype(np.float32)
        term, trunc = a["term"], a["trunc"]
        dones = term | trunc
        infos = [{"e_d": e, "e_theta": t, "TimeLimit.truncated": False}
                 for e, t in zip(a["ed"].tolist(), a["eth"].tolist(), strict=True)]
        for i in np.flatnonzero(dones).tolist():
            te, tr = bool(term[i]), bool(trunc[i])
            info = infos[i]
            info["TimeLimit.truncated"] = tr and not te
            info["status"], info["message"], info["metrics"] = s.episode_end(a, i, te, tr)
            info["terminal_observation"] = obs[i].copy()
            # SB3's reset on the same step: robot i alone, with TrackEnv's next seed.
            a["reset"][i] = True
            a["seeds"][i] = int(self._rngs[i].integers(0, _MAX_SEED))
            s.step(a, self._act, i, i + 1)
            a["reset"][i] = False
            obs[i] = a["obs"][i]
        return obs, rews, dones.copy(), infos

    def close(self):
        self._v.close()

    def set_start(self, offset, heading):
        """The largest offset [m] and heading [rad] of the drawn starts of the episodes
        that start from now on (``start="drawn"``): a curriculum of start poses."""
        self._v._s.set_start(offset, heading)

    @property
    def poses(self):
        """Camera poses ``[x, y, psi]`` of the robots now, shape (num_envs, 3)."""
        return self._v._a["W"][:, KE.E_POSE:KE.E_POSE + 3].copy()

    @property
    def plant_states(self):
        """True states of the robots now, shape (num_envs, 6) (privileged information)."""
        return self._v.plant_states

    def _targets(self, indices):
        return list(range(self.num_envs)) if indices is None else list(
            self._get_indices(indices))

    def get_attr(self, attr_name, indices=None):
        value = getattr(self, attr_name)
        return [value for _ in self._targets(indices)]

    def set_attr(self, attr_name, value, indices=None):
        raise ConfigError("TrackSB3VecEnv's robots share one configuration; set "
                          f"{attr_name!r} when creating it")

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        raise ConfigError(f"TrackSB3VecEnv has no per-robot {method_name!r}; its robots are "
                          "stepped together in compiled code")

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False for _ in self._targets(indices)]
