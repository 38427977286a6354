"""The compiled RTI NMPC against CasADi/IPOPT in the same process: per solve and per run.

    python bench/nmpc_speed.py [--scenario adrc-plus-circle] [--repeat 3]

Both solve the problem of ``bsrtrack.nmpc`` (24 s horizon in 0.8 s intervals,
EKF, a solve every 0.2 s: 750 solves in the 150 s run).  Per-solve times:
IPOPT's are the wall time of each CasADi call (``solve_times``); the RTI's
are the wall time of each control step that solves, driven from Python
through `bsrtrack.nmpc.CompiledNMPC` (so they include the EKF update and
about a microsecond of call overhead).  The 150 s run is `bsrtrack.simulate`
with the scenario's NMPC: one compiled call for the RTI (best of
``--repeat``), the Python-driven loop for IPOPT.  Ratios are IPOPT / RTI.
"""

import argparse
import dataclasses
import time

import numpy as np

import bsrtrack as bt
from bsrtrack.nmpc import NMPCConfig


class _TimedSolves:
    """Wraps a controller; keeps the wall time of every step that solves."""

    def __init__(self, ctrl, every):
        self.ctrl, self.every, self.k, self.times = ctrl, every, 0, []
        self.output = ctrl.output

    def reset(self, pose, reference):
        self.ctrl.reset(pose, reference)
        self.k = 0

    def step(self, t, pose, reference):
        t0 = time.perf_counter()
        f = self.ctrl.step(t, pose, reference)
        if self.k % self.every == 0:
            self.times.append(time.perf_counter() - t0)
        self.k += 1
        return f


def _stats(times):
    t = np.asarray(times) * 1e3
    return np.percentile(t, 50), np.percentile(t, 95), t.max()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="adrc-plus-circle")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    base = bt.load_scenario(args.scenario)
    rows = {}
    for label, cfg in (("rti (1 iteration)", NMPCConfig()),
                       ("rti (3 iterations)", NMPCConfig(iterations=3)),
                       ("ipopt", NMPCConfig(solver="ipopt"))):
        sc = dataclasses.replace(base, controller=cfg)
        bt.simulate(dataclasses.replace(sc, simulation=dataclasses.replace(
            sc.simulation, duration=1.0, steady_window=0.5)), record_every=0,
            progress=None)  # compile / build once
        inner = cfg.make(sc.thrusters, sc.simulation.period, sc.nominal_model, sc.trajectory)
        inner.reset(tuple(sc.initial.pose), None)
        inner.step(0.0, tuple(sc.initial.pose), None)  # first call: numba loads its code
        ctrl = _TimedSolves(inner, cfg.resolve_every)
        r_py = bt.simulate(sc, record_every=0, controller=ctrl, progress=None)
        times = ctrl.times if cfg.compiled else inner.solve_times
        runs = []
        for _ in range(args.repeat if cfg.compiled else 1):
            t0 = time.perf_counter()
            r = bt.simulate(sc, record_every=0, progress=None)
            runs.append(time.perf_counter() - t0)
        rows[label] = (*_stats(times), min(runs), len(times), r.metrics["ed_ss"],
                       r.metrics["nmpc_failed_solves"], r_py.metrics["ed_ss"])
    print(f"scenario {args.scenario}, 150 s, {rows['ipopt'][4]} solves per run")
    print("| solver | solve p50 [ms] | p95 [ms] | max [ms] | 150 s run [s] | ed_ss [mm] | "
          "failed solves |")
    print("|---|---|---|---|---|---|---|")
    for label, (p50, p95, mx, run, _, ed, failed, _) in rows.items():
        print(f"| {label} | {p50:.3f} | {p95:.3f} | {mx:.3f} | {run:.3f} | {ed * 1e3:.4f} | "
              f"{int(failed)} |")
    ip = rows["ipopt"]
    for label in ("rti (1 iteration)", "rti (3 iterations)"):
        r = rows[label]
        print(f"IPOPT / {label}: solve p50 {ip[0] / r[0]:.0f}x, p95 {ip[1] / r[1]:.0f}x, "
              f"max {ip[2] / r[2]:.0f}x, 150 s run {ip[3] / r[3]:.0f}x")


if __name__ == "__main__":
    main()
