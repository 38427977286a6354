"""serve's memory over a day of control periods: the resident set against time.

    python bench/serve_memory.py [--hours 24] [--log] [--samples 97]

Runs `bsrtrack.deploy.serve.serve`'s own loop (its link, supervisor,
controller and, with ``--log``, its MCAP writer) in this process against a
robot on 127.0.0.1 that sends a pose every 20 ms and a heartbeat every
second, on a simulated clock: waiting for the socket advances the clock to
the loop's next wake-up or the robot's next pose instead of sleeping, so a
day of 50 Hz periods (4.32 million poses and replies) takes minutes of CPU.
The robot flies the reference (``adrc-plus-circle``, stretched to the
soak).  The resident set (VmRSS) is sampled at even steps of simulated
time; the growth is the least-squares slope over the samples after the
first simulated hour (warm-up: the allocator and the first failsafe), with
its 95% interval, in bytes per hour.
"""

import argparse
import json
import math
import socket
import sys
import time

from bsrtrack.kernels.reference import PSIR, XR, YR

PERIOD = 0.02
_BLOCK = 10_000  # reference rows computed at a time for the robot


def _rss():
    with open("/proc/self/statm") as fh:
        import os
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def _free_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _SimClock:
    """The loop's clock: scaled seconds that move only when `_Robot.wait` moves them."""

    scale = 1.0

    def __init__(self, *_):
        self.t = 1000.0

    def now(self):
        return self.t

    def wall(self, dt):
        return dt


class _Robot:
    """The robot on the other end, driven by the loop's waits (see the module docstring)."""

    def __init__(self, scenario, port, periods, samples, on_sample):
        from bsrtrack.deploy.link import ROBOT_ID, open_link
        self.link = open_link(f"udpout:127.0.0.1:{port}", ROBOT_ID)
        self.traj = scenario.trajectory
        self.clock = None
        self.next_pose = None
        self.next_hb = None
        self.k = 0
        self.periods = periods
        self.every = max(periods // max(samples - 1, 1), 1)
        self.on_sample = on_sample
        self.replies = 0

    def wait(self, conn, timeout):
        """serve's ``wait_readable``: advance the clock, sending what falls due."""
        from bsrtrack.deploy.link import send_heartbeat, send_pose
        c = self.clock
        if self.next_pose is None:
            self.next_pose = self.next_hb = c.t
        target = c.t + max(timeout, 0.0)
        while True:
            batch = self.link.read()  # drain serve's replies (a real robot reads them)
            if batch is None:
                break
            self.replies += len(batch)
        if self.next_hb <= min(target, self.next_pose):
            c.t = max(c.t, self.next_hb)
            send_heartbeat(self.link, robot=True)
            self.next_hb += 1.0
            return
        if self.next_pose > target:
            c.t = target
            return
        c.t = max(c.t, self.next_pose)
        if self.k < self.periods:
            i = self.k % _BLOCK
            if i == 0:  # the reference's next block of rows: x, y, path heading
                import numpy as np
                tab = self.traj.table((self.k + np.arange(_BLOCK)) * PERIOD)
                self.block = tab[:, [XR, YR, PSIR]].tolist()
            send_pose(self.link, int(round(c.t * 1e6)), self.block[i])
        self.k += 1
        self.next_pose += PERIOD
        if self.k % self.every == 0 or self.k == self.periods:
            self.on_sample(self.k, _rss())


def soak(hours=24.0, samples=97, log=None, warmup_hours=1.0, progress=None, on_sample=None):
    """Run serve for ``hours`` of simulated 50 Hz periods; RSS samples and the fitted growth.

    Returns
    -------
    dict
        ``periods``, ``samples`` ([simulated hours, RSS bytes] pairs), the
        growth after ``warmup_hours`` in bytes per hour with its 95% interval,
        the RSS range after warm-up, the wall time and serve's summary.
        ``on_sample(period, rss)`` is called at each sample.
    """
    import numpy as np

    import bsrtrack as bt
    import bsrtrack.deploy.serve as srv
    periods = int(round(hours * 3600 / PERIOD))
    duration = periods * PERIOD + 5.0  # the mission outlasts the soak: serve stops on idle
    sc = bt.load_scenario("adrc-plus-circle", [f"simulation.duration={duration:g}",
                                               "initial.pose=[1.0, 0.0, 1.5707963267948966]"])
    port = _free_port()
    points = []

    def sample(k, rss):
        if on_sample is not None:
            on_sample(k, rss)
        points.append((k * PERIOD / 3600, rss))
        if progress:
            progress(f"{k * PERIOD / 3600:6.2f} h  RSS {rss / 2**20:7.1f} MiB")
    robot = _Robot(sc, port, periods, samples, sample)
    old_clock, old_wait = srv.Clock, srv.wait_readable

    def clock(scale):
        robot.clock = _SimClock()
        return robot.clock
    srv.Clock, srv.wait_readable = clock, robot.wait
    t0 = time.perf_counter()
    try:
        summary = srv.serve(sc, f"udpin:127.0.0.1:{port}", log=log, idle_stop=1.0,
                            overwrite=True)
    finally:
        srv.Clock, srv.wait_readable = old_clock, old_wait
        robot.link.close()
    wall = time.perf_counter() - t0
    h = np.array([p[0] for p in points])
    rss = np.array([p[1] for p in points], dtype=float)
    keep = h >= warmup_hours
    rec = {"hours": hours, "periods": periods, "wall_s": wall, "log": log is not None,
           "samples": [[float(a), int(b)] for a, b in points],
           "rss_first": int(rss[0]), "rss_last": int(rss[-1]),
           "replies_seen_by_robot": robot.replies,
           "summary": {k: summary[k] for k in ("stopped", "poses", "replies",
                                                "deadline_misses", "mode")}}
    if keep.sum() >= 3:
        x, y = h[keep], rss[keep]
        A = np.c_[x, np.ones_like(x)]
        coef, res, *_ = np.linalg.lstsq(A, y, rcond=None)
        dof = len(x) - 2
        s2 = float(res[0]) / dof if len(res) and dof > 0 else 0.0
        se = math.sqrt(s2 / float(((x - x.mean()) ** 2).sum()))
        rec.update({"growth_bytes_per_hour": float(coef[0]),
                    "growth_ci95": [float(coef[0] - 1.96 * se), float(coef[0] + 1.96 * se)],
                    "rss_range_after_warmup": [int(y.min()), int(y.max())],
                    "rss_spread_after_warmup": int(y.max() - y.min())})
    return rec


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--hours", type=float, default=24.0, help="simulated hours of 50 Hz periods")
    p.add_argument("--samples", type=int, default=97)
    p.add_argument("--warmup", type=float, default=1.0, help="hours left out of the fit")
    p.add_argument("--log", help="also write serve's MCAP log here")
    p.add_argument("--json", help="write the record here")
    args = p.parse_args(argv)
    rec = soak(args.hours, args.samples, args.log, args.warmup,
               progress=lambda line: print(line, file=sys.stderr, flush=True))
    text = json.dumps({k: v for k, v in rec.items() if k != "samples"}, indent=2)
    print(text)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rec, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
