"""ADRC+ option variants on chosen protocol cells: median / p99 [mm] and lost.

``python studies/adrc_options_sweep.py N VARIANTS [PATHS] [CONDITIONS]``: the
protocol's ADRC+ (tuned preset) with each variant's fields replaced (a JSON
list of objects, e.g. ``'[{"yaw_brake": 0.2}, {"yaw_brake": 0.3}]'``) on
the paths (comma-separated, default the design set's curved paths) and
conditions (default ``mismatch``), over the protocol's draws ``P.draws(N)``
(seed 12345).  One line per variant.
"""

import dataclasses
import json
import sys

import numpy as np

from bsrtrack import simulate_batch
from bsrtrack.experiments import protocol as P


def main(n, variants, paths=("figure-eight-1.5", "sinusoid-0.3", "circle-0.5"),
         conditions=("mismatch",)):
    d, idx = P.draws(n), np.arange(n)
    base = P.controllers()["adrc-plus"]
    for kw in variants:
        ctrl = dataclasses.replace(base, **kw)
        row = []
        for path in paths:
            traj = {**P.DESIGN, **P.HELD_OUT}[path]
            for cond in conditions:
                sc = P.base_scenario(path, traj, cond, ctrl)
                b = simulate_batch(sc, idx, P.cell_overrides(sc, path, cond, d, idx),
                                   progress=None)
                s = P.batch_distribution(b)
                row.append(f"{path}/{cond} {1e3 * s['median']:.1f} / {1e3 * s['p99']:.1f} mm, "
                           f"{100 * s['lost']:.1f}%")
        print(json.dumps(kw), " | ".join(row), flush=True)


if __name__ == "__main__":
    args = sys.argv[1:]
    kwargs = {}
    if len(args) > 2:
        kwargs["paths"] = args[2].split(",")
    if len(args) > 3:
        kwargs["conditions"] = args[3].split(",")
    main(int(args[0]), json.loads(args[1]), **kwargs)
