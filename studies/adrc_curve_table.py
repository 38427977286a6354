"""ADRC+ before and after the yaw braking curve and acceleration feed-forward, every cell.

Runs the protocol's ADRC+ (the tuned preset, `bsrtrack.experiments.protocol`)
on every design and held-out path under every condition, over the
protocol's draws (``P.draws(n)``, seed 12345), three times: with
``yaw_brake = 0`` and ``yaw_accel_feedforward = false`` (ADRC+ before them),
with the acceleration feed-forward only, and with the shipped defaults
(both), and prints one Markdown table: median / p99 / max [mm]
and the fraction of draws lost.  Usage:
``python studies/adrc_curve_table.py [n_draws]`` (1000: about 12 minutes on 2 cores).
"""

import dataclasses
import sys

import numpy as np

from bsrtrack import simulate_batch
from bsrtrack.experiments import protocol as P

VARIANTS = {"before": {"yaw_brake": 0.0, "yaw_accel_feedforward": False},
            "accel. feed-forward only": {"yaw_brake": 0.0}, "after (both)": {}}


def cell(ctrl, path, traj, cond, d, idx):
    sc = P.base_scenario(path, traj, cond, ctrl)
    b = simulate_batch(sc, idx, P.cell_overrides(sc, path, cond, d, idx), progress=None)
    return P.batch_distribution(b)


def _fmt(s):
    return (f"{1e3 * s['median']:.1f} / {1e3 * s['p99']:.1f} / {1e3 * s['max']:.1f}, "
            f"{100 * s['lost']:.1f}%")


def main(n=1000):
    d, idx = P.draws(n), np.arange(n)
    base = P.controllers()["adrc-plus"]
    ctrls = {k: dataclasses.replace(base, **v) for k, v in VARIANTS.items()}
    print(f"n = {n} draws per cell; median / p99 / max [mm], lost")
    print("| set | path | condition | " + " | ".join(VARIANTS) + " |")
    print("|---|---|---|" + "---|" * len(VARIANTS))
    for set_name, paths in (("design", P.DESIGN), ("held-out", P.HELD_OUT)):
        for path, traj in paths.items():
            for _, cond in P.cells({path: traj}):
                row = [_fmt(cell(c, path, traj, cond, d, idx)) for c in ctrls.values()]
                print(f"| {set_name} | {path} | {cond} | " + " | ".join(row) + " |", flush=True)


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 1000)
