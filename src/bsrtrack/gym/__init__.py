"""Gymnasium environments of the BSR tracking task (needs ``pip install "bsrtrack[gym]"``).

Importing this module registers:

- ``bsrtrack/Track-v0``: one robot, `TrackEnv`; with
  ``gymnasium.make_vec("bsrtrack/Track-v0", num_envs=N,
  vectorization_mode="vector_entry_point")`` the compiled vector
  environment `TrackVectorEnv`, which steps N robots in one call.

Stable-Baselines3 (``pip install "bsrtrack[rl]"``): ``make_vec_env("bsrtrack/Track-v0",
n_envs=N)`` and ``check_env`` work as they are (actions in [-1, 1], float32,
finite observation bounds, ``render_mode="rgb_array"``), and
`bsrtrack.gym.sb3.TrackSB3VecEnv` is an SB3 ``VecEnv`` over the compiled
vector environment.

``import bsrtrack`` does not import gymnasium.
"""

from gymnasium.envs.registration import register, registry

from .env import OBS_NAMES, TrackEnv
from .vector import TrackVectorEnv

__all__ = ["TrackEnv", "TrackVectorEnv", "OBS_NAMES", "ENV_ID"]

ENV_ID = "bsrtrack/Track-v0"

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="bsrtrack.gym.env:TrackEnv",
             vector_entry_point="bsrtrack.gym.vector:TrackVectorEnv")
