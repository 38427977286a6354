"""ADRC+ station keeping: the hold radius on splines that are in neither protocol set.

    python studies/adrc_hold_radius.py [N] [R ...]

The protocol's splines end after about a minute, so their final window is
station keeping at the last waypoint.  This runs two other splines (random
waypoints of seeds 303 and 404, 0.1 and 0.09 m/s), nominal, random
mismatch, the noisy late camera and a 3 cm/s current, with the tuned
ADRC+ and each hold radius R [m] (default 0, 0.01, 0.015, 0.02), over N
draws (default 300) of their own seed (777).  One line per cell and R:
median, p95, p99, max [mm] and the fraction lost.
"""

import dataclasses
import sys

import numpy as np

from bsrtrack import simulate_batch
from bsrtrack.experiments import protocol as P
from bsrtrack.trajectories import Waypoints

PATHS = {"spline-303": Waypoints(points=P._random_waypoints(303), speed=0.1, accel=0.01),
         "spline-404": Waypoints(points=P._random_waypoints(404), speed=0.09, accel=0.01)}


def main(n=300, radii=(0.0, 0.01, 0.015, 0.02)):
    P.check_paths(PATHS)
    d, idx = P.draws(n, seed=777), np.arange(n)
    base = P.controllers()["adrc-plus"]
    for name, traj in PATHS.items():
        for cond in ("nominal", "mismatch", "camera", "current"):
            for r in radii:
                sc = P.base_scenario(name, traj, cond, dataclasses.replace(base, hold_radius=r))
                b = simulate_batch(sc, idx, P.cell_overrides(sc, name, cond, d, idx),
                                   progress=None)
                s = P.batch_distribution(b)
                print(f"{name} {cond:9s} R={r:.3f} m: " + ", ".join(
                    f"{k} {1e3 * s[k]:.2f}" for k in ("median", "p95", "p99", "max"))
                    + f" mm, lost {100 * s['lost']:.1f}%", flush=True)


if __name__ == "__main__":
    args = sys.argv[1:]
    main(int(args[0]) if args else 300, tuple(map(float, args[1:])) or (0.0, 0.01, 0.015, 0.02))
