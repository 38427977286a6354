"""Steps per second of Stable-Baselines3's DummyVecEnv over TrackEnv and of TrackSB3VecEnv.

    python bench/sb3_vec.py [--robots 1024] [--dummy 16] [--seconds 5]

Both on ``paper-circle`` with random actions in [-1, 1] (drawn beforehand, so
drawing them is not timed), episodes of the full 150 s, resets included.
"""

import argparse
import os
import time

import numpy as np


def rate(venv, n, seconds, seed=0, cpu=False):
    """Robot-steps per wall second (``cpu``: also per CPU-second of this process)."""
    acts = np.random.default_rng(seed).uniform(-1, 1, (64, n, 2)).astype(np.float32)
    venv.seed(seed)
    venv.reset()
    for k in range(20):  # warm up
        venv.step(acts[k % 64])
    steps, t0, c0 = 0, time.perf_counter(), time.process_time()
    while time.perf_counter() - t0 < seconds:
        for k in range(64):
            venv.step(acts[k])
        steps += 64 * n
    wall = steps / (time.perf_counter() - t0)
    return (wall, steps / (time.process_time() - c0)) if cpu else wall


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
    d_wall, d_cpu = rate(dummy, args.dummy, args.seconds, cpu=True)
    f_wall, f_cpu = rate(fast, args.robots, args.seconds, cpu=True)
    load = os.getloadavg()[0]
    print(f"cores {os.cpu_count()}, load average {load:.1f}; robot-steps per wall second "
          f"(per CPU-second): DummyVecEnv x{args.dummy} {d_wall:,.0f} ({d_cpu:,.0f}), "
          f"TrackSB3VecEnv x{args.robots} {f_wall:,.0f} ({f_cpu:,.0f}); ratio "
          f"{f_wall / d_wall:.1f}x ({f_cpu / d_cpu:.1f}x)")


if __name__ == "__main__":
    main()
