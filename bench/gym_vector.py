"""Throughput of the Gymnasium environments, side by side in one process.

``python bench/gym_vector.py --out BENCHMARKS.md`` measures robot-steps per
second (one step: one 20 ms control period of one robot: allocation, two
RK4 substeps, disturbance and camera draws, observer, observation, reward)
of ``TrackVectorEnv`` with 1,024 robots on 1 and 2 threads, and of
Gymnasium's ``SyncVectorEnv`` over 1,024 single ``TrackEnv`` (a Python loop
over single environments, ``vectorization_mode="sync"``), with the same
random wrench actions; and, for scale, the batch engine's closed loop.  It
writes its section of BENCHMARKS.md (``bench/run.py`` keeps it).
"""

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import gymnasium as gym
import numba
import numpy as np

import bsrtrack
import bsrtrack.gym  # noqa: F401

N_ROBOTS = 1024
HEADING = "## Gymnasium environments"


def vector_rate(threads, steps, reps):
    venv = bsrtrack.gym.TrackVectorEnv(N_ROBOTS, scenario="paper-circle", threads=threads)
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (steps, N_ROBOTS, 2)) * venv.single_action_space.high
    venv.reset(seed=0)
    venv.step(acts[0])  # compiled, caches warm
    rates = []
    for _ in range(reps):
        t, c = time.perf_counter(), time.process_time()
        for k in range(steps):
            venv.step(acts[k])
        n = N_ROBOTS * steps
        rates.append((n / (time.perf_counter() - t), n / (time.process_time() - c)))
    venv.close()
    return rates


def batch_rate(threads):
    """The compiled closed loop (ADRC) of ``simulate_batch``, for scale: the same machine load."""
    t, c = time.perf_counter(), time.process_time()
    bsrtrack.simulate_batch("paper-circle", seeds=64, keep="metrics", threads=threads)
    return 64 * 7500 / (time.perf_counter() - t), 64 * 7500 / (time.process_time() - c)


def sync_rate(steps):
    """Gymnasium's ``SyncVectorEnv``: a Python loop over ``N_ROBOTS`` single environments."""
    envs = gym.make_vec("bsrtrack/Track-v0", num_envs=N_ROBOTS, vectorization_mode="sync",
                        scenario="paper-circle")
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (steps, N_ROBOTS, 2)) * envs.single_action_space.high
    envs.reset(seed=0)
    envs.step(acts[0])
    t = time.perf_counter()
    for k in range(steps):
        envs.step(acts[k])
    rate = N_ROBOTS * steps / (time.perf_counter() - t)
    envs.close()
    return rate


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", help="BENCHMARKS.md to update (default: print only)")
    ap.add_argument("--steps", type=int, default=300, help="vector steps per repetition")
    ap.add_argument("--reps", type=int, default=5, help="repetitions per thread count")
    args = ap.parse_args()
    t0 = time.perf_counter()
    v1, v2, b1, b2 = [], [], [], []
    batch_rate(1)  # compiled
    for _ in range(2):  # interleaved: every row sees the same machine load
        v1 += vector_rate(1, args.steps, args.reps)
        v2 += vector_rate(min(2, numba.config.NUMBA_NUM_THREADS), args.steps, args.reps)
        b1.append(batch_rate(1))
        b2.append(batch_rate(min(2, numba.config.NUMBA_NUM_THREADS)))
    single = sync_rate(20)
    wall = time.perf_counter() - t0
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")

    def m(r):
        wall, cpu = np.array(r).T
        return f"{wall.max() / 1e6:.2f}", f"{np.median(wall) / 1e6:.2f}", f"{np.median(cpu) / 1e6:.2f}"

    lines = [
        HEADING,
        "",
        f"Command: `python bench/gym_vector.py {' '.join(sys.argv[1:])}` ({wall:.0f} s; "
        f"{os.cpu_count()} logical cores, load average {load:.1f} at the end; "
        f"Python {platform.python_version()}, numba {numba.__version__}, "
        f"gymnasium {gym.__version__}, bsrtrack {bsrtrack.__version__}). A robot-step is one "
        "20 ms control period of one robot on `paper-circle` (allocation, 2 RK4 substeps, "
        "disturbance and camera draws, velocity observer, observation, reward), "
        "random wrench actions.",
        "",
        "| environment | robots | threads | best, wall [M robot-steps/s] | median, wall | "
        "median per CPU-second [M robot-steps/s] |",
        "|---|---|---|---|---|---|",
        f"| `TrackVectorEnv` (one compiled call per step) | {N_ROBOTS} | 1 | {' | '.join(m(v1))} |",
        f"| `TrackVectorEnv` (one compiled call per step) | {N_ROBOTS} | 2 | {' | '.join(m(v2))} |",
        f"| `SyncVectorEnv` (Gymnasium's loop over {N_ROBOTS} single `TrackEnv`) | {N_ROBOTS} | "
        f"1 | {single / 1e6:.3f} | - | - |",
        f"| for scale: `simulate_batch` closed loop with ADRC, 64 runs | 64 | 1 | {' | '.join(m(b1))} |",
        f"| for scale: `simulate_batch` closed loop with ADRC, 64 runs | 64 | 2 | {' | '.join(m(b2))} |",
        "",
        f"The vector environment is {max(w for w, _ in v2) / single:.0f}x the loop over single "
        f"environments (2 threads, best). {len(v1)} repetitions of {args.steps} steps per thread "
        "count, interleaved with the batch runs. Per CPU-second counts the time of all the "
        "process's threads (`time.process_time`), which other work on the machine distorts "
        "less than the wall clock: on idle cores the wall-clock rate of n threads approaches n "
        "times it.",
    ]
    text = "\n".join(lines)
    print(text)
    if args.out:
        path = Path(args.out)
        old = path.read_text(encoding="utf-8") if path.exists() else ""
        parts = old.rstrip("\n").split("\n## ")
        # Replace this script's section (up to the next heading), or append it.
        kept = [p for p in parts[1:] if not ("## " + p).startswith(HEADING)]
        head = "\n## ".join([parts[0], *kept]).rstrip("\n")
        new = head + "\n\n" + text + "\n" if old else text + "\n"
        tmp = path.with_suffix(".tmp")
        tmp.write_text(new, encoding="utf-8")
        tmp.replace(path)


if __name__ == "__main__":
    main()
