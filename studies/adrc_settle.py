"""ADRC+ convergence from the protocol's drawn start poses, and station keeping, against the NMPC.

    python studies/adrc_settle.py [--draws 50] [--paths design] [--conditions nominal,mismatch]
        [--controllers adrc-plus,nmpc] [--set key=value ...] [--variant name:key=value,...]

Runs the protocol's own cells (`bsrtrack.experiments.protocol`: its base
scenario, draws, per-draw overrides and drawn start poses, its whole-run
metrics and its `distribution`) on:

- ``design``: the protocol's design paths and three design missions defined
  here, which are in neither protocol set (a lawnmower of other size, spacing
  and turn radius, a rounded pentagon, a station keeping after a 1.8 m
  approach in another direction), run over the missions' 240 s;
- ``held-out``: the protocol's held-out smooth paths; ``missions``: its
  held-out missions; or a comma-separated list of path names.

Per cell it prints, over the draws: median and p99 of the final-window mean
e_d, the median p95 of e_d after settling, the median and p95 settle time
(5 cm for 10 s; a draw that never settles counts as never) and the fraction
lost.  ``--set`` changes a field of the ADRC+ configuration for every ADRC+
row; ``--variant`` adds a row (``name:key=value,key=value``), for ablations.
``--json FILE`` writes every cell's distribution.
"""

import argparse
import dataclasses
import json
import sys
import time

import numpy as np

from bsrtrack.batch import simulate_batch
from bsrtrack.experiments import protocol as P
from bsrtrack.trajectories import Lawnmower, RoundedPolygon, StationKeeping

#: Missions the approach and station-keeping mechanisms were developed on: in
#: neither protocol set (their geometry differs from every held-out mission).
DESIGN_MISSIONS = {
    "lawnmower-d": Lawnmower(origin=(0.0, 0.0), width=3.0, height=1.6, spacing=0.8,
                             turn_radius=0.35, speed=0.1, accel=0.01),
    "pentagon-d": RoundedPolygon(vertices=((0.0, 0.0), (2.5, 0.0), (3.3, 2.2), (1.25, 3.6),
                                           (-0.8, 2.2)), radius=(0.45,), laps=1, speed=0.1,
                                 accel=0.01),
    "station-d": StationKeeping(points=((0.0, 0.0), (1.0, 1.5)), dwell=(0.0, 240.0),
                                speed=0.1, accel=0.01),
}
ALL = {**P.DESIGN, **P.HELD_OUT, **P.MISSIONS, **DESIGN_MISSIONS}
SETS = {"design": [*P.DESIGN, *DESIGN_MISSIONS], "design-missions": list(DESIGN_MISSIONS),
        "held-out": list(P.HELD_OUT), "missions": list(P.MISSIONS)}


def cell(cfg, path, cond, n, d):
    """`bsrtrack.experiments.protocol.distribution` of one cell, draws ``0 .. n-1``."""
    idx = np.arange(n)
    sc = P.base_scenario(path, ALL[path], cond, cfg)
    if path in DESIGN_MISSIONS:
        sc = dataclasses.replace(sc, simulation=dataclasses.replace(
            sc.simulation, duration=P.MISSION_DURATION))
    b = simulate_batch(sc, idx, P.cell_overrides(sc, path, cond, d, idx), progress=False)
    return P.batch_distribution(b)


def fmt(r):
    return (f"ed {1e3 * r['median']:6.2f} / {1e3 * r['p99']:7.2f} mm | p95set "
            f"{1e3 * r['p95_settled_median']:5.1f} mm | settle {r['settle_median']:5.1f} "
            f"(p95 {r['settle_p95']:5.1f}) s | lost {100 * r['lost']:4.1f}%")


def _value(v):
    low = v.lower()
    if low in ("true", "false"):
        return low == "true"
    try:
        return float(v)
    except ValueError:
        return v


def _sets(items):
    return {k: _value(v) for k, v in (kv.split("=", 1) for kv in items if kv)}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--draws", type=int, default=50)
    ap.add_argument("--paths", default="design")
    ap.add_argument("--conditions", default="nominal,mismatch,camera")
    ap.add_argument("--controllers", default="adrc-plus,nmpc")
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--variant", action="append", default=[])
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    names = a.controllers.split(",")
    ctrls = P.controllers(nmpc="nmpc" in names)
    rows = {}
    if "adrc-plus" in names:
        rows["adrc-plus"] = dataclasses.replace(ctrls["adrc-plus"], **_sets(a.set))
    for v in a.variant:
        label, _, kvs = v.partition(":")
        rows[label] = dataclasses.replace(ctrls["adrc-plus"], **{**_sets(a.set),
                                                                 **_sets(kvs.split(","))})
    if "nmpc" in names:
        rows["nmpc"] = ctrls["nmpc"]
    paths = []
    for p in a.paths.split(","):
        paths += SETS.get(p, [p])
    d = P.draws(a.draws)
    out = {}
    for p in paths:
        for cond in a.conditions.split(","):
            for label, cfg in rows.items():
                t0 = time.perf_counter()
                r = cell(cfg, p, cond, a.draws, d)
                out[f"{label}|{p}|{cond}"] = r
                print(f"{p:18s} {cond:9s} {label:14s} {fmt(r)} ({time.perf_counter() - t0:.0f} s)",
                      flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"draws": a.draws, "cells": out}, f, indent=1)


if __name__ == "__main__":
    sys.exit(main())
