"""Steps per second of Stable-Baselines3's DummyVecEnv over TrackEnv and of TrackSB3VecEnv.

    python bench/sb3_vec.py [--robots 1024] [--dummy 16] [--seconds 5]

Both on ``paper-circle`` with random actions in [-1, 1] (drawn beforehand, so
drawing them is not timed), episodes of the full 150 s, resets included.
"""

import argparse
import os
import time

import numpy as np


def rate(venv, n, seconds, seed=0):
    acts = np.random.default_rng(seed).uniform(-1, 1, (64, n, 2)).astype(np.float32)
    venv.seed(seed)
    venv.reset()
    for k in range(20):  # warm up
        venv.step(acts[k % 64])
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for k in range(64):
            venv.step(acts[k])
        steps += 64 * n
    return steps / (time.perf_counter() - t0)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--robots", type=int, default=1024)
    p.add_argument("--dummy", type=int, default=16)
    p.add_argument("--seconds", type=float, default=5.0)
    args = p.parse_args()
    from stable_baselines3.common.vec_env import DummyVecEnv

    from bsrtrack.gym import TrackEnv
    from bsrtrack.gym.sb3 import TrackSB3VecEnv
    dummy = DummyVecEnv([lambda: TrackEnv("paper-circle") for _ in range(args.dummy)])
    fast = TrackSB3VecEnv(args.robots, scenario="paper-circle")
    r_dummy = rate(dummy, args.dummy, args.seconds)
    r_fast = rate(fast, args.robots, args.seconds)
    print(f"cores {os.cpu_count()}; DummyVecEnv x{args.dummy}: {r_dummy:,.0f} steps/s; "
          f"TrackSB3VecEnv x{args.robots}: {r_fast:,.0f} steps/s; ratio {r_fast / r_dummy:.1f}x")


if __name__ == "__main__":
    main()
