"""ADRC+ on missions: line-arc routes (rounded square, lawnmower) and station keeping.

    python studies/missions_adrc.py [--draws 100] [--paths square,lawnmower,hold]
        [--conditions nominal,mismatch,camera] [--controllers adrc-plus,nmpc]
        [--set key=value ...]

The routes are built here (straight legs joined by circular arcs, travelled at a
constant speed: the curvature, and so the path heading rate, steps at every
tangent point) and run in the protocol's cells (`bsrtrack.experiments.protocol`:
its base scenario, draws and per-draw overrides, drawn start poses).  Per cell
it prints, over the draws: the median and p99 of the final-30-s mean e_d, the
median whole-run p95 of e_d after settling, the median settle time (the first
time after which e_d stays within 5 cm for 10 s) and the fraction lost (final
window mean e_d above 0.15 m, or never settled, or diverged).

``--set`` overrides a field of the ADRC+ configuration (``--set progress_gain=0.5``)
for ablations.
"""

import argparse
import dataclasses
import math
import sys
import time

import numpy as np

from bsrtrack.batch import simulate_batch
from bsrtrack.experiments import protocol as P
from bsrtrack.kernels import loop as L
from bsrtrack.trajectories import Waypoints, _Trajectory, reference_table

SETTLE_BAND, SETTLE_HOLD = 0.05, 10.0  # [m], [s]


@dataclasses.dataclass(frozen=True)
class LineArc(_Trajectory):
    """Straight legs joined by circular arcs, at ``speed`` [m/s].

    ``segments``: ``("line", x0, y0, heading, length)`` or ``("arc", cx, cy,
    radius, start_angle, sweep)`` (sweep > 0: counter-clockwise), in order and
    tangent-continuous.  ``closed``: travel the route round and round; else
    hold its last point.
    """

    segments: tuple = ()
    speed: float = 0.1
    closed: bool = True

    def _lengths(self):
        return np.array([s[4] if s[0] == "line" else abs(s[5]) * s[3] for s in self.segments])

    @property
    def length(self):
        return float(self._lengths().sum())

    def table(self, t):
        t = np.asarray(t, dtype=float)
        lens = self._lengths()
        cum = np.concatenate([[0.0], np.cumsum(lens)])
        d = self.speed * t
        if self.closed:
            d = np.mod(d, cum[-1])
        moving = d < cum[-1]
        d = np.minimum(d, cum[-1] - 1e-12)
        idx = np.clip(np.searchsorted(cum, d, side="right") - 1, 0, len(lens) - 1)
        x, y, vx, vy, ax, ay = (np.zeros_like(t) for _ in range(6))
        for i, seg in enumerate(self.segments):
            m = idx == i
            u = d[m] - cum[i]
            v = self.speed
            if seg[0] == "line":
                _, x0, y0, hd, _ = seg
                c, s = math.cos(hd), math.sin(hd)
                x[m], y[m], vx[m], vy[m] = x0 + c * u, y0 + s * u, v * c, v * s
            else:
                _, cx, cy, rad, a0, sw = seg
                sg = math.copysign(1.0, sw)
                a = a0 + sg * u / rad
                x[m], y[m] = cx + rad * np.cos(a), cy + rad * np.sin(a)
                vx[m], vy[m] = -sg * v * np.sin(a), sg * v * np.cos(a)
                ax[m], ay[m] = -v * v / rad * np.cos(a), -v * v / rad * np.sin(a)
        if not self.closed:
            for arr in (vx, vy, ax, ay):
                arr[~moving] = 0.0
        return reference_table(x, y, vx, vy, ax, ay)


def rounded_polygon(corners, radius, speed=0.1):
    """Closed route round ``corners`` (counter-clockwise), each rounded with ``radius``,
    starting at the middle of the first side."""
    pts = np.asarray(corners, float)
    n = len(pts)
    segs = []
    for i in range(n):
        a, b, c = pts[i], pts[(i + 1) % n], pts[(i + 2) % n]
        d1 = (b - a) / np.linalg.norm(b - a)
        d2 = (c - b) / np.linalg.norm(c - b)
        turn = math.atan2(d1[0] * d2[1] - d1[1] * d2[0], d1 @ d2)
        cut = radius * math.tan(abs(turn) / 2)
        # leg from the previous corner's tangent point (or the side's middle) to this one
        segs.append((a, b, d1, cut, turn))
    out = []
    for i, (a, b, d1, cut, turn) in enumerate(segs):
        prev_cut = segs[i - 1][3]
        start = a + d1 * prev_cut
        length = np.linalg.norm(b - a) - prev_cut - cut
        out.append(("line", *start, math.atan2(d1[1], d1[0]), length))
        t1 = b - d1 * cut
        normal = np.array([-d1[1], d1[0]]) * math.copysign(1.0, turn)
        centre = t1 + radius * normal
        a0 = math.atan2(t1[1] - centre[1], t1[0] - centre[0])
        out.append(("arc", *centre, radius, a0, turn))
    # start at the middle of the first side: split its leg
    _, x0, y0, hd, length = out[0]
    half = length / 2
    first = ("line", x0 + half * math.cos(hd), y0 + half * math.sin(hd), hd, half)
    last = ("line", x0, y0, hd, half)
    return LineArc(tuple([first] + out[1:] + [last]), speed, True)


def lawnmower(legs=5, leg=2.5, spacing=0.6, speed=0.1):
    """Boustrophedon: ``legs`` legs of ``leg`` [m] along x, ``spacing`` [m] apart, joined by
    semicircles of radius spacing / 2; open (holds the last point)."""
    r = spacing / 2
    out = []
    for i in range(legs):
        y0 = i * spacing
        east = i % 2 == 0
        x0 = 0.0 if east else leg
        out.append(("line", x0, y0, 0.0 if east else math.pi, leg))
        if i < legs - 1:
            cx = leg if east else 0.0
            # from the leg's end (below the centre) round to the next leg's start
            out.append(("arc", cx, y0 + r, r, -math.pi / 2, math.pi if east else -math.pi))
    return LineArc(tuple(out), speed, False)


PATHS = {
    "square": rounded_polygon([(-1, -1), (1, -1), (1, 1), (-1, 1)], 0.3),
    "lawnmower": lawnmower(),
    "hold": Waypoints(points=((0.0, 0.0), (2.0, 0.0)), speed=0.1, accel=0.02),
}


def whole_run(tr, h):
    """Settle time [s] (inf if never), p95 and max of e_d after settling [m] per run."""
    ed = tr[:, :, L.T_E_D]
    n, m = ed.shape
    hold = int(round(SETTLE_HOLD / h))
    settle, p95, mx = np.full(n, np.inf), np.full(n, np.nan), np.full(n, np.nan)
    for i in range(n):
        above = np.flatnonzero(~(ed[i] <= SETTLE_BAND))
        # first index j such that ed[j:j+hold] all within the band ... and the run lasts
        bad = np.zeros(m + 1, int)
        bad[above + 1] = 1
        c = np.cumsum(bad)
        ok = np.flatnonzero(c[hold:] - c[:-hold] == 0) if m > hold else []
        if len(ok):
            j = ok[0]
            settle[i] = tr[i, j, L.T_T]
            p95[i] = np.percentile(ed[i, j:], 95)
            mx[i] = ed[i, j:].max()
    return settle, p95, mx


def run_cell(ctrl, path, traj, cond, n, d, keep_traces=False):
    idx = np.arange(n)
    sc = P.base_scenario(path, traj, cond, ctrl)
    b = simulate_batch(sc, idx, P.cell_overrides(sc, path, cond, d, idx), keep="decimated",
                       decimate=5, progress=False)
    h = sc.simulation.period * 5
    settle, p95, mx = whole_run(b.traces, h)
    ed = b.metrics["ed_ss"]
    ok = P.completed(b.status)
    lost = ~ok | ~(ed <= P.LOST)
    res = {"ed": ed, "settle": settle, "p95": p95, "max": mx, "lost": lost}
    if keep_traces:
        res["batch"] = b
    return res


def fmt(res):
    ed, st, p95 = res["ed"], res["settle"], res["p95"]
    fin = np.isfinite(st)
    return (f"ed med {1e3 * np.nanmedian(ed):7.1f} p99 {1e3 * np.nanpercentile(ed, 99):7.1f} mm"
            f" | p95-after-settle med {1e3 * np.nanmedian(p95) if fin.any() else np.nan:6.1f} mm"
            f" | settle med {np.median(st):6.1f} s p99 {np.percentile(st, 99):6.1f} s"
            f" | lost {100 * res['lost'].mean():5.1f}% never-settled {100 * (~fin).mean():5.1f}%")


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--draws", type=int, default=100)
    ap.add_argument("--paths", default="square,lawnmower,hold")
    ap.add_argument("--conditions", default="nominal,mismatch,camera")
    ap.add_argument("--controllers", default="adrc-plus,nmpc")
    ap.add_argument("--set", action="append", default=[])
    a = ap.parse_args(argv)
    ctrls = P.controllers(nmpc="nmpc" in a.controllers)
    over = {}
    for kv in a.set:
        k, v = kv.split("=", 1)
        over[k] = {"true": True, "false": False}.get(v.lower(), v)
        if isinstance(over[k], str):
            over[k] = float(v)
    if over:
        ctrls["adrc-plus"] = dataclasses.replace(ctrls["adrc-plus"], **over)
    d = P.draws(a.draws)
    for path in a.paths.split(","):
        for cond in a.conditions.split(","):
            for cname in a.controllers.split(","):
                t0 = time.perf_counter()
                res = run_cell(ctrls[cname], path, PATHS[path], cond, a.draws, d)
                print(f"{path:10s} {cond:9s} {cname:10s} {fmt(res)} "
                      f"({time.perf_counter() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    sys.exit(main())
