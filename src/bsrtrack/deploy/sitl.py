"""``bsrtrack sitl``: the scenario's robot as a MAVLink vehicle (software in the loop).

The plant side is the simulator's own kernels, period by period, exactly
as ``simulate`` runs them: the camera (``camera_measure``), the disturbance
forces, the ocean current, the propeller dynamics and failures and RK4
(``advance_period``), and the metrics (``metrics_update``).  What changes
is the controller: at period ``k`` the SITL sends the camera's pose,
stamped with the period's time on the shared `Clock`, waits up to
``reply_wait`` (wall seconds) for the SET_ACTUATOR_CONTROL_TARGET that
answers it, and integrates the period with the newest forces it has
(zero-order hold; the propellers start at ``f_static``).  A reply that
comes in time gives the same loop as ``simulate``.

Faults (`Faults`) sit between the plant and the socket: packet loss and
latency with jitter in both directions, camera blackouts, single invalid
(NaN) or jumped poses, poses stamped ahead, a robot clock that steps, stray
bytes and truncated frames on the wire, heartbeat gaps; a propeller failure
is the scenario's ``[propellers] fail_*``.

Before its first period the SITL waits for serve's HEARTBEAT (sending its
own five times a second), so the two can be started in either order.  Its
verdict scores each period against the reference serve used: serve sends
``REF <stamp_0> <held>`` (STATUSTEXT) when its reference starts and when
its origin moves, and the period stamped ``s`` is scored against the
reference row at ``(s - stamp_0) - held``.
"""

import heapq
import math
import time
from dataclasses import dataclass

import numpy as np

from .._validate import nonnegative
from ..errors import BsrtrackError, ConfigError
from ..kernels import metrics as Km
from ..kernels.camera import N_CAMERA_STATE, camera_measure
from ..kernels.environment import N_CURRENT_STATE
from ..kernels.loop import OUTCOME_COMPLETED, RUNNING, advance_period, check_state, stream_keys
from ..kernels.outputs import N_CTRL_OUT, O_SCALE
from ..kernels.thrust import F_STATIC
from ..simulation import run_status, scenario_vectors
from ..status import RunStatus
from .clock import Clock
from .link import (
    ROBOT_ID,
    SERVE_ID,
    forces_from_message,
    open_link,
    send_heartbeat,
    send_pose,
    wait_readable,
)

__all__ = ["Faults", "run_sitl", "SITL_TOPICS"]

SITL_TOPICS = ("/sitl/meta", "/sitl/period")


def _intervals(obj, name):
    for iv in getattr(obj, name):
        if len(iv) != 2 or not (math.isfinite(iv[0]) and math.isfinite(iv[1]) and iv[0] < iv[1]):
            raise ConfigError(f"{name} intervals must be START:END with START < END [s], "
                              f"got {iv!r}")


@dataclass(frozen=True)
class Faults:
    """Faults the SITL injects (times [s] from its start).

    Attributes
    ----------
    loss : float
        Probability that a packet is lost, each direction.
    latency, jitter : float
        One-way delay [s]: ``latency + U(0, jitter)`` per packet, each
        direction (jitter reorders packets).
    blackouts : tuple of (start, end)
        The camera delivers nothing in these intervals.
    invalid_at : tuple of float
        Send a pose with ``x = NaN`` at the first period at or after each time.
    jump_at : tuple of float
        Send a pose offset by ``jump`` [m] in x at the first period at or after each time.
    jump : float
    heartbeat_gaps : tuple of (start, end)
        No HEARTBEAT in these intervals.
    ahead_at : tuple of float
        Send the pose of the first period at or after each time stamped
        ``ahead`` [s] later than it was taken.
    ahead : float
    clock_step_at : float, optional
        From this time on the robot's stamps are ``clock_step`` [s] off (a
        reboot steps them back).
    clock_step : float
    stray_every : float
        Every this many seconds a pose's datagram gets a stray MAVLink
        start byte in front (0xFD and 0xFE in turn); 0: never.
    truncate_every : float
        Every this many seconds a pose's datagram loses its last 5 bytes
        (the pose is lost); 0: never.
    seed : int
        Seed of the network faults.
    """

    loss: float = 0.0
    latency: float = 0.0
    jitter: float = 0.0
    blackouts: tuple = ()
    invalid_at: tuple = ()
    jump_at: tuple = ()
    jump: float = 0.5
    heartbeat_gaps: tuple = ()
    ahead_at: tuple = ()
    ahead: float = 3600.0
    clock_step_at: float = None
    clock_step: float = -10.0
    stray_every: float = 0.0
    truncate_every: float = 0.0
    seed: int = 0

    def __post_init__(self):
        nonnegative(self, "loss", "latency", "jitter", "stray_every", "truncate_every")
        if self.loss >= 1:
            raise ConfigError(f"--loss must be a probability below 1, got {self.loss!r}")
        _intervals(self, "blackouts")
        _intervals(self, "heartbeat_gaps")

    def to_dict(self):
        from dataclasses import asdict
        return asdict(self)


def _inside(t, intervals):
    return any(a <= t < b for a, b in intervals)


class _Network:
    """Loss, latency and jitter on packets in both directions."""

    def __init__(self, conn, faults, clock):
        self.conn = conn
        self.f = faults
        self.clock = clock
        self.rng = np.random.default_rng(faults.seed)
        self.out, self.inbox = [], []
        self.n = 0
        self.lost_out = self.lost_in = 0

    def _delay(self):
        return self.f.latency + (self.rng.uniform(0.0, self.f.jitter) if self.f.jitter else 0.0)

    def send(self, buf):
        """Returns False if the packet was lost."""
        if self.f.loss and self.rng.uniform() < self.f.loss:
            self.lost_out += 1
            return False
        d = self._delay()
        if d <= 0.0:
            self.conn.write(buf)
        else:
            self.n += 1
            heapq.heappush(self.out, (self.clock.now() + d, self.n, buf))
        return True

    def receive(self, msg, now):
        if self.f.loss and self.rng.uniform() < self.f.loss:
            self.lost_in += 1
            return
        self.n += 1
        heapq.heappush(self.inbox, (now + self._delay(), self.n, msg))

    def pump(self, now):
        """Send what is due; return the messages due for delivery."""
        while self.out and self.out[0][0] <= now:
            self.conn.write(heapq.heappop(self.out)[2])
        due = []
        while self.inbox and self.inbox[0][0] <= now:
            due.append(heapq.heappop(self.inbox)[2])
        return due

    def next_due(self):
        times = [q[0][0] for q in (self.out, self.inbox) if q]
        return min(times) if times else math.inf


def warm_up_plant(scenario):
    """Run each plant kernel once (loads them, or compiles them into an empty cache)."""
    sim = scenario.simulation
    v = scenario_vectors(scenario, record_every=0)
    key_d, key_cam, key_c = (np.uint64(k) for k in stream_keys(v.seed))
    x = v.x0.copy()
    fs = v.thrusters[F_STATIC]
    cmd = np.full(N_CTRL_OUT, np.nan)
    cmd[:4] = fs
    cmd[O_SCALE] = 1.0
    acc = np.zeros(Km.N_ACC)
    Km.metrics_reset(acc)
    camera_measure(v.camera, np.zeros(N_CAMERA_STATE), x, 0, key_cam, np.zeros(3))
    Km.metrics_update(acc, x, v.reference, 0, cmd, 0.0, sim.period, 0, sim.settle_tol, fs)
    advance_period(x, cmd, v.plant, v.thrusters, v.disturbance, v.propellers,
                   np.zeros(N_CURRENT_STATE), np.full(4, fs), key_d, key_c, 0, 0.0, sim.period,
                   sim.substeps, np.zeros(3))


def _stamp_of(k, t0, h, faults):
    """The stamp [us, the robot's clock] of period ``k``'s pose (an "ahead" pose's aside)."""
    stamp = int(round((t0 + k * h) * 1e6))
    if faults.clock_step_at is not None and k * h >= faults.clock_step_at:
        stamp += int(round(faults.clock_step * 1e6))
    return stamp


def _wait_for_serve(conn, link, timeout, progress):
    """Send HEARTBEATs five times a second until serve's first one comes back."""
    if progress:
        progress(f"sitl: waiting up to {timeout:g} s for serve's HEARTBEAT on {link}")
    t_end = time.monotonic() + timeout
    next_hb = 0.0
    while time.monotonic() < t_end:
        if time.monotonic() >= next_hb:
            send_heartbeat(conn, robot=True)
            next_hb = time.monotonic() + 0.2
        batch = conn.read()
        if batch is None:
            wait_readable(conn, min(0.05, max(next_hb - time.monotonic(), 0.0)))
            continue
        if any(r.type == "HEARTBEAT" and (r.system, r.component) == SERVE_ID for r in batch):
            return
    conn.close()
    signed = " (or serve's signing key differs)" if conn.signing is not None else ""
    raise BsrtrackError(f"no HEARTBEAT from serve on {link} within {timeout:g} s{signed}; start "
                        "`bsrtrack serve ... --link udpin:...` first, on the same port")


def run_sitl(scenario, link, *, faults=None, time_scale=1.0, reply_wait=0.005, log=None,
             pose_message="ATT_POS_MOCAP", start_delay=0.5, progress=None, overwrite=False,
             key=None, link_id=1, wait_serve=300.0, foxglove=None):
    """Run the scenario's robot as a MAVLink vehicle for its duration.

    Parameters
    ----------
    scenario : Scenario
    link : str
        Where the controller is, e.g. ``udpout:127.0.0.1:14550``.
    faults : Faults
    time_scale : float
        Simulated seconds per wall second (`Clock`), the same as the serve's.
    reply_wait : float
        Longest wait for the reply to a pose [wall s] (at most 80% of a period).
    log : str or Path, optional
        MCAP file (``/sitl/*`` topics).
    foxglove : str or int, optional
        Also publish the log's channels live on a Foxglove WebSocket server at
        ``PORT`` or ``HOST:PORT`` (docs/foxglove.md).
    pose_message : {"ATT_POS_MOCAP", "VISION_POSITION_ESTIMATE"}
    start_delay : float
        Wall seconds between serve's first HEARTBEAT and the first period.
    key : bytes, optional
        32-byte MAVLink 2 signing key (the same as serve's).
    link_id : int
        Signing link id of the SITL's packets.
    wait_serve : float
        Wall seconds to wait for serve's first HEARTBEAT before giving up
        with a `BsrtrackError`.

    Returns
    -------
    dict
        ``status`` and ``message`` (as ``simulate``'s: tracking, lost,
        diverged; failed when fewer periods than the scenario's were
        tracked), the run's metrics (those of ``simulate``, ``e_d`` against
        the reference started at the first pose delivered) and link statistics.
    """
    from .._version import __version__
    faults = faults or Faults()
    if pose_message not in ("ATT_POS_MOCAP", "VISION_POSITION_ESTIMATE"):
        raise ConfigError(f"--pose-message must be ATT_POS_MOCAP or VISION_POSITION_ESTIMATE, "
                          f"got {pose_message!r}")
    clock = Clock(time_scale)
    sim = scenario.simulation
    h, n_steps, n_sub = sim.period, sim.n_steps, sim.substeps
    v = scenario_vectors(scenario, record_every=0)
    ref = v.reference
    ss_start = max(n_steps - int(round(sim.steady_window * sim.control_rate)), 0)
    wait = min(float(reply_wait), 0.8 * clock.wall(h))
    key_d, key_cam, key_c = (np.uint64(k) for k in stream_keys(v.seed))
    x = v.x0.copy()
    fs = v.thrusters[F_STATIC]
    cmd = np.full(N_CTRL_OUT, np.nan)
    cmd[:4] = fs
    cmd[O_SCALE] = 1.0
    cmd_stamp = -1
    cmd_k = -1  # period of the pose the forces in use answer (stamps may step back)
    fa = np.full(4, fs)
    cs, cur = np.zeros(N_CAMERA_STATE), np.zeros(N_CURRENT_STATE)
    tau_d, pose = np.zeros(3), np.zeros(3)
    acc = np.zeros(Km.N_ACC)
    Km.metrics_reset(acc)
    met = np.zeros(Km.N_MET)
    met[Km.M_DIVERGED_T] = np.nan
    writer = None
    if log is not None or foxglove is not None:
        from .mcaplog import LogWriter
        writer = LogWriter(log, SITL_TOPICS, overwrite=overwrite, live=foxglove)
        writer.write("/sitl/meta", {"kind": "sitl", "version": __version__,
                                    "scenario": scenario.to_dict(), "config": faults.to_dict(),
                                    "options": {"link": str(link), "time_scale": clock.scale,
                                                "reply_wait": wait, "period": h}})
    warm_up_plant(scenario)  # before the clock starts (a cold call takes tens of ms)
    conn = open_link(link, ROBOT_ID, key=key, link_id=link_id)
    _wait_for_serve(conn, link, wait_serve, progress)
    net = _Network(conn, faults, clock)
    invalid = sorted(faults.invalid_at)
    jumps = sorted(faults.jump_at)
    ahead = sorted(faults.ahead_at)
    next_stray = next_trunc = 0.0
    j_last = -1
    sent_at = {}  # stamp -> (period, time sent)
    stats = {"poses_sent": 0, "poses_lost": 0, "blackout_periods": 0, "on_time": 0,
             "late_or_missing": 0, "statustext": 0, "stray_bytes": 0, "truncated": 0,
             "serve_done": False}
    ref_origin = {}  # serve's reference origin: "stamp0" [us] and "held" [us]
    from .serve import Quantiles
    rtts = Quantiles()  # fixed memory however long the run
    k0 = None  # period of the first pose delivered: the reference's t = 0
    k_done = 0
    ok = True
    outcome = OUTCOME_COMPLETED
    time.sleep(start_delay)
    t0 = clock.now()
    next_hb = t0
    # Run until serve says DONE (its reference is held during failsafes, so it may end
    # later than n_steps), at most 1.5 times the duration plus 10 s.
    n_max = int(1.5 * n_steps) + int(round(10.0 / h))

    def service(until, want_k=None):
        """Run the network until ``until`` (or the reply to the pose of period ``want_k``)."""
        nonlocal cmd_stamp, cmd_k, next_hb
        while True:
            now = clock.now()
            if now >= next_hb:
                if not _inside(now - t0, faults.heartbeat_gaps):
                    net.send(send_heartbeat(conn, robot=True, send=False))
                next_hb += 1.0
            while True:
                batch = conn.read()
                if batch is None:
                    break
                for r in batch:
                    if (r.system, r.component) != SERVE_ID:
                        conn.drop("not_serve", f"{r.system}:{r.component}")
                        continue
                    m = r.msg
                    if r.type == "SET_ACTUATOR_CONTROL_TARGET":
                        if (m.target_system, m.target_component) == ROBOT_ID:
                            net.receive(m, now)
                    elif r.type == "STATUSTEXT":
                        stats["statustext"] += 1
                        if m.text.startswith("DONE"):
                            stats["serve_done"] = True
                        elif m.text.startswith("REF "):
                            _, s0, held = m.text.split()
                            ref_origin.update(stamp0=int(s0), held=int(held))
            for m in net.pump(now):
                got = forces_from_message(m, scenario.thrusters.f_max)
                if got is not None and got[0] in sent_at and sent_at[got[0]][0] > cmd_k:
                    cmd_stamp = got[0]
                    cmd_k, t_sent = sent_at[cmd_stamp]
                    cmd[:4] = got[1]
                    rtts.add(now - t_sent)
            if want_k is not None and cmd_k >= want_k:
                return True
            if now >= until:
                return False
            nxt = min(until, next_hb, net.next_due())
            wait_readable(conn, clock.wall(nxt - now))

    try:
        for k in range(n_max):
            t_k = t0 + k * h
            service(t_k)
            camera_measure(v.camera, cs, x, k, key_cam, pose)
            stamp = wire_stamp = _stamp_of(k, t0, h, faults)
            t_rel = k * h
            sent = "blackout"
            if _inside(t_rel, faults.blackouts):
                stats["blackout_periods"] += 1
            else:
                p = (float(pose[0]), float(pose[1]), float(pose[2]))
                if invalid and t_rel >= invalid[0]:
                    invalid.pop(0)
                    p, sent = (math.nan, p[1], p[2]), "invalid"
                elif jumps and t_rel >= jumps[0]:
                    jumps.pop(0)
                    p, sent = (p[0] + faults.jump, p[1], p[2]), "jump"
                elif ahead and t_rel >= ahead[0]:
                    ahead.pop(0)
                    sent, wire_stamp = "ahead", stamp + int(round(faults.ahead * 1e6))
                else:
                    sent = "pose"
                buf = send_pose(conn, wire_stamp, p, pose_message, send=False)
                if faults.stray_every and t_rel >= next_stray:
                    next_stray += faults.stray_every
                    buf = (b"\xfd" if stats["stray_bytes"] % 2 == 0 else b"\xfe") + buf
                    stats["stray_bytes"] += 1
                elif faults.truncate_every and t_rel >= next_trunc:
                    next_trunc += faults.truncate_every
                    buf = buf[:-5]
                    stats["truncated"] += 1
                if net.send(buf):
                    stats["poses_sent"] += 1
                    sent_at[wire_stamp] = (k, clock.now())
                    sent_at.pop(_stamp_of(k - 500, t0, h, faults), None)  # bounded memory
                    if k0 is None and sent == "pose":
                        k0 = k
                else:
                    stats["poses_lost"] += 1
                    sent = "lost"
            on_time = sent != "blackout" and service(clock.now() + wait * clock.scale,
                                                     want_k=k)
            if k0 is not None:
                stats["on_time" if on_time else "late_or_missing"] += 1
            j = k - k0 if k0 is not None else -1
            if ref_origin:  # serve's own reference time for this stamp
                j = int(round(((stamp - ref_origin["stamp0"]) - ref_origin["held"]) * 1e-6 / h))
            if j <= j_last:  # a reference time serve holds (on_recovery = "hold"): scored once
                j = -1
            ed = eth = math.nan
            if 0 <= j < n_steps:
                j_last = j
                ed, eth = Km.metrics_update(acc, x, ref, j, cmd, j * h, h, ss_start,
                                            sim.settle_tol, fs)
            xs = x.copy()
            advance_period(x, cmd, v.plant, v.thrusters, v.disturbance, v.propellers, cur, fa,
                           key_d, key_c, k, t_rel, h, n_sub, tau_d)
            if writer is not None:
                writer.write("/sitl/period", {
                    "k": k, "t": t_rel, "stamp_us": stamp, "state": xs, "pose": pose,
                    "sent": sent, "forces": cmd[:4], "forces_stamp_us": cmd_stamp,
                    "on_time": bool(on_time), "t_ref": j * h if j >= 0 else math.nan,
                    "e_d": ed, "e_theta": eth})
            if j >= 0:
                k_done = j + 1
            # The simulator's divergence rule, against the reference row in use.
            code = check_state(x, ref, min(max(j_last, 0), n_steps - 1), sim.diverge_distance,
                               sim.diverge_speed)
            if code != RUNNING:
                ok, outcome = False, code
                met[Km.M_DIVERGED_T] = t_rel + h
                break
            if stats["serve_done"]:
                break
    finally:
        service(clock.now())
        conn.close()
        if writer is not None:
            writer.close()
    Km.metrics_finalize(acc, met, k_done, ss_start, h)
    if outcome == OUTCOME_COMPLETED and k_done < n_steps:
        status, message = RunStatus.FAILED, f"only {k_done} of {n_steps} periods tracked"
    else:
        status, message = run_status(outcome, met, sim)
    metrics = {name: (float(val) if math.isfinite(val) else None)
               for name, val in zip(Km.METRIC_NAMES, met, strict=True)}
    stats.update({
        "ok": ok, "k0": k0, "packets_lost_out": net.lost_out, "packets_lost_in": net.lost_in,
        "reply_rtt_s": rtts.summary(),
        "on_time_rate": stats["on_time"] / max(stats["on_time"] + stats["late_or_missing"], 1)})
    if progress:
        progress(f"sitl: {message}; {k_done} periods, ed_ss = {metrics['ed_ss']}, replies on "
                 f"time {stats['on_time_rate']:.2%}")
    return {"status": status, "message": message, "metrics": metrics, "link": stats}
