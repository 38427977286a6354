"""ADRC+ (tuned preset) on every design and held-out cell of the protocol.

    python studies/adrc_cells.py [N] [field=value ...]

N draws (default 200; seed 12345, the protocol's ``draws(N)``) per cell, for
every condition of the protocol (``protocol.cells``); ``field=value``
replaces an `ADRCPlusConfig` field of the tuned preset (for example
``current_gain=0``, the state before the current observer).  Prints one line
per cell: median, p95, p99, max [mm] of the final-window mean e_d and the
fraction lost.
"""

import dataclasses
import sys
import time

import numpy as np

from bsrtrack import simulate_batch
from bsrtrack.experiments import protocol as P


def _value(text):
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    try:
        return float(text)
    except ValueError:
        return text


def main(argv):
    n = int(argv[0]) if argv and "=" not in argv[0] else 200
    changes = dict(a.split("=", 1) for a in argv if "=" in a)
    ctrl = P.controllers()["adrc-plus"]
    ctrl = dataclasses.replace(ctrl, **{k: _value(v) for k, v in changes.items()})
    d, idx = P.draws(n), np.arange(n)
    paths = P.DESIGN | P.HELD_OUT
    t0 = time.perf_counter()
    for path, cond in P.cells(paths):
        sc = P.base_scenario(path, paths[path], cond, ctrl)
        b = simulate_batch(sc, idx, P.cell_overrides(sc, path, cond, d, idx))
        s = P.batch_distribution(b)
        tag = "design  " if path in P.DESIGN else "held-out"
        print(f"{tag} {path:18s} {cond:19s} med {1e3 * s['median']:6.1f} "
              f"p95 {1e3 * s['p95']:6.1f} p99 {1e3 * s['p99']:6.1f} max {1e3 * s['max']:7.1f} "
              f"lost {100 * s['lost']:5.1f}%", flush=True)
    print(f"# {n} draws, {changes or 'tuned preset'}, {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main(sys.argv[1:])
