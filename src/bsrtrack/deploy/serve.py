"""``bsrtrack serve``: the scenario's controller in real time over MAVLink.

One thread, one loop: each pose message is answered at once by one control
step (`failsafe.Supervisor.pose`), timed by the pose's own stamp; a
watchdog runs at the control rate (`Supervisor.tick`) and heartbeats go out
at 1 Hz.  Every event and every reply goes to the MCAP log with its timing.

Only the robot drives the controller: poses and heartbeats are taken only
from the robot's ``(system, component)`` and from its address (``udpin``:
the address of its first accepted message, pinned for the run; ``udpout``:
the address given), commands only from the ground stations' ids, and with a
signing key only from packets signed with it (`link.Link`).  Everything else
is dropped, counted and reported with its sender at most once a second.
The loop reads a bounded number of datagrams between two looks at the
clock, so no flood of packets can hold up the watchdog.
"""

import math
import signal
import time

from ..status import StopReason
from .clock import Clock
from .failsafe import FailsafeConfig, Supervisor
from .link import (
    GROUND_ID,
    POSE_MESSAGES,
    ROBOT_ID,
    SERVE_ID,
    open_link,
    pose_from_message,
    send_forces,
    send_heartbeat,
    send_statustext,
    wait_readable,
)

__all__ = ["serve", "SERVE_TOPICS", "Quantiles", "DONE_TEXT"]

SERVE_TOPICS = ("/bsrtrack/meta", "/bsrtrack/input", "/bsrtrack/period", "/bsrtrack/event",
                "/bsrtrack/link")
_MISSION_START = 300  # MAV_CMD_MISSION_START
#: STATUSTEXT sent when the scenario's duration is over.
DONE_TEXT = "DONE reference finished"
#: Datagrams read at most between two looks at the clock.
MAX_READS = 64


class Quantiles:
    """Percentiles of a long stream in fixed memory: a log-spaced histogram.

    Bins are 1% wide from 1 ns to 1e4 s (p50/p95/p99 within 1% of the exact
    value); the maximum and the count are exact.  A day of replies at 50 Hz
    needs the same 17 kB as a minute.
    """

    _LO, _HI, _STEP = 1e-9, 1e4, math.log(1.01)

    def __init__(self):
        import numpy as np
        self._n_bins = int(math.log(self._HI / self._LO) / self._STEP) + 2
        self.counts = np.zeros(self._n_bins, dtype=np.int64)
        self.n = 0
        self.max = -math.inf

    def add(self, value):
        if value is None or not math.isfinite(value):
            return
        self.n += 1
        self.max = max(self.max, value)
        i = 0 if value <= self._LO else int(math.log(value / self._LO) / self._STEP) + 1
        self.counts[min(i, self._n_bins - 1)] += 1

    def _value(self, q):
        import numpy as np
        i = int(np.searchsorted(np.cumsum(self.counts), q * self.n, side="left"))
        return min(self._LO * math.exp(self._STEP * (i - 0.5)) if i else 0.0, self.max)

    def summary(self):
        """p50, p95, p99, max and n, as `report.percentiles` (None when empty)."""
        if not self.n:
            return None
        return {"p50": self._value(0.5), "p95": self._value(0.95), "p99": self._value(0.99),
                "max": float(self.max), "n": self.n}


class _Recorder:
    """Feeds the supervisor and logs each event and reply (no-op log if None)."""

    def __init__(self, sup, log):
        self.sup = sup
        self.log = log
        self.seq = 0

    def event(self, kind, t, **fields):
        self.seq += 1
        if self.log is not None:
            self.log.write("/bsrtrack/input", {"seq": self.seq, "kind": kind, "t": t, **fields})
        return self.seq


class _Stop(Exception):
    """SIGTERM (or SIGINT) received: stop with the safe output."""

    def __init__(self, signum):
        super().__init__(signum)
        self.signum = signum


def serve(scenario, link, *, log=None, config=None, start_on_command=False, start_after=None,
          time_scale=1.0, idle_stop=None, progress=None, overwrite=False, robot_id=ROBOT_ID,
          ground_ids=(GROUND_ID,), key=None, link_id=0,
          foxglove=None):
    """Run the controller against a MAVLink robot until the scenario's duration is over.

    Parameters
    ----------
    scenario : Scenario
    link : str
        ``udpin:HOST:PORT``, ``udpout:HOST:PORT``, ``tcp:...`` or a serial
        port ``/dev/ttyUSB0:115200`` (`link.parse_link`).
    log : str or Path, optional
        MCAP file to write.
    foxglove : str or int, optional
        Also publish the log's channels live on a Foxglove WebSocket server at
        ``PORT`` or ``HOST:PORT`` (docs/foxglove.md).
    config : FailsafeConfig
    start_on_command : bool
        Start the reference at a COMMAND_LONG MAV_CMD_MISSION_START (from a
        ground station) instead of the first good pose.
    start_after : float, optional
        Start the reference at the first good pose this many (scaled)
        seconds after serve starts.
    time_scale : float
        Simulated seconds per wall second, shared with a SITL (`Clock`).
    idle_stop : float, optional
        Stop after this many wall-clock seconds without a pose, once poses
        have come (None: wait until the duration is over, SIGINT or SIGTERM).
    progress : callable, optional
        Receives one line at each stage of the start, per failsafe
        transition, per second with dropped packets, and at the end.
    robot_id : (int, int)
        The robot's ``(system, component)``: poses and heartbeats come from it only.
    ground_ids : sequence of (int, int)
        Ground stations whose commands (MAV_CMD_MISSION_START) are obeyed.
    key : bytes, optional
        32-byte MAVLink 2 signing key: every packet out is signed, every
        packet in must be (`link.read_key`).
    link_id : int
        Signing link id of serve's packets.

    Returns
    -------
    dict
        Summary: why it stopped, counts, deadline misses, compute and pose
        age percentiles [s], dropped packets by reason, failsafe mode.
    """
    from .._version import __version__
    config = config or FailsafeConfig()
    t_compile = time.monotonic()
    if progress:
        progress(f"serve: {scenario.name}: loading the compiled controller (the first run "
                 "after an install or upgrade compiles it, a minute or more; `bsrtrack "
                 "warm-up` does it ahead)")
    _warm_up(scenario, config)
    if progress:
        progress(f"serve: controller ready in {time.monotonic() - t_compile:.1f} s")
    clock = Clock(time_scale)
    t_start = clock.now()
    start_at = None if start_after is None else t_start + float(start_after)
    sup = Supervisor(scenario, config, start_on_command, start_at=start_at)
    writer = None
    if log is not None or foxglove is not None:
        from .mcaplog import LogWriter
        writer = LogWriter(log, SERVE_TOPICS, overwrite=overwrite, live=foxglove)
        writer.write("/bsrtrack/meta", {
            "kind": "serve", "version": __version__, "scenario": scenario.to_dict(),
            "config": config.to_dict(),
            "options": {"link": str(link), "start_on_command": bool(start_on_command),
                        "start_at": start_at, "t_start": t_start,
                        "wall_start_unix": writer.wall_start_ns * 1e-9,
                        "robot_id": list(robot_id),
                        "ground_ids": [f"{g[0]}:{g[1]}" for g in ground_ids],
                        "signed": key is not None,
                        "time_scale": clock.scale, "period": sup.h}})
    conn = None
    rec = _Recorder(sup, writer)
    h = sup.h
    computes, ages = Quantiles(), Quantiles()
    stop, stop_detail = StopReason.COMPLETED, ""
    ctx = _Context(sup, rec, clock, writer, computes, ages, progress, t_start, robot_id,
                   {tuple(g) for g in ground_ids})
    old_handlers = _catch_signals()
    try:
        conn = ctx.conn = open_link(link, SERVE_ID, key=key, link_id=link_id)
        if progress:
            progress(f"serve: {scenario.name} listening on {link} for robot "
                     f"{robot_id[0]}:{robot_id[1]}" + (" (signed)" if key is not None else ""))
        ctx.last_pose = clock.now()
        next_tick = ctx.last_pose + h
        ctx.next_hb = ctx.last_pose
        next_drop_report = ctx.last_pose + 1.0
        while not sup.done:
            # Messages first (after a stall, poses waiting in the socket did arrive), but a
            # bounded number: the watchdog below runs every period whatever arrives.
            budget = clock.now() + 0.25 * h
            for _ in range(MAX_READS):
                batch = conn.read()
                if batch is None:
                    break
                for r in batch:
                    _handle(r, ctx)
                if sup.done or clock.now() >= budget:
                    break
            _report(conn, sup, writer, progress, t_start)
            if sup.done:
                break
            now = clock.now()
            if now >= ctx.next_hb:
                _heartbeat(ctx)
            expiry = sup.expiry()
            if now >= next_tick or now > expiry:
                seq = rec.event("tick", now)
                reply = sup.tick(now)
                if reply is not None:
                    _send(conn, sup, reply, seq, now, clock, writer, None, robot_id)
                _report(conn, sup, writer, progress, t_start)
                if now >= next_tick:
                    next_tick += h
                    if next_tick < now:  # fell behind by more than a period: re-phase
                        next_tick = now + h
                expiry = sup.expiry()
            if now >= next_drop_report:
                _report_drops(ctx, now)
                next_drop_report = now + 1.0
            if (idle_stop is not None and sup.last_stamp is not None
                    and clock.wall(now - ctx.last_pose) > idle_stop):
                stop, stop_detail = StopReason.IDLE, f"no pose for {idle_stop:g} s"
                break
            wake = min(next_tick, ctx.next_hb, expiry + 1e-6, next_drop_report)
            wait_readable(conn, clock.wall(wake - clock.now()))
        if sup.done:
            _safe_stop(ctx, DONE_TEXT, 6)  # the SITL stops at this
    except (_Stop, KeyboardInterrupt) as exc:
        signum = exc.signum if isinstance(exc, _Stop) else signal.SIGINT
        name = signal.Signals(signum).name
        if signum == signal.SIGINT:
            stop = StopReason.INTERRUPTED
        else:
            stop, stop_detail = StopReason.TERMINATED, f"terminated by {name}"
        if conn is not None:
            _safe_stop(ctx, f"STOP serve {name}: safe output", 4)
    finally:
        _restore_signals(old_handlers)
        if conn is not None:
            _report(conn, sup, writer, progress, t_start)
            _report_drops(ctx, clock.now())
            conn.close()
        if writer is not None:
            writer.close()
    summary = _summary(sup, stop, computes, ages, conn)
    summary["stopped_detail"] = stop_detail
    if progress:
        progress(f"serve: {stop_detail or stop}; {summary['replies']} replies, "
                 f"{summary['deadline_misses']} late ({summary['deadline_miss_rate']:.3%})"
                 + (f", {sum(summary['dropped'].values())} packets dropped"
                    if summary["dropped"] else ""))
    return summary


class _Context:
    """What `_handle` needs of the loop."""

    def __init__(self, sup, rec, clock, writer, computes, ages, progress, t_start, robot_id,
                 ground_ids):
        self.sup, self.rec, self.clock, self.writer = sup, rec, clock, writer
        self.computes, self.ages, self.progress, self.t_start = computes, ages, progress, t_start
        self.robot_id, self.ground_ids = tuple(robot_id), ground_ids
        self.conn = None
        self.last_pose = self.next_hb = 0.0
        self.reported = {}
        self.ref_origin = None


def _catch_signals():
    """SIGTERM and SIGINT stop the loop with the safe output (main thread only)."""
    import threading
    if threading.current_thread() is not threading.main_thread():
        return None

    def stop(signum, frame):
        raise _Stop(signum)
    return {s: signal.signal(s, stop) for s in (signal.SIGTERM, signal.SIGINT)}


def _restore_signals(old):
    for s, handler in (old or {}).items():
        signal.signal(s, handler)


def _heartbeat(ctx):
    if ctx.conn.peer is not None:
        send_heartbeat(ctx.conn, robot=False, ok=not ctx.sup.active)
    ctx.next_hb = max(ctx.next_hb + 1.0, ctx.clock.now() - 1.0)


def _safe_stop(ctx, text, severity):
    """The safe output and a STATUSTEXT, three times (UDP may lose one)."""
    sup = ctx.sup
    for _ in range(3):
        send_forces(ctx.conn, sup.last_raw, sup.safe_forces, sup.f_max,
                    target=ctx.robot_id)
        send_statustext(ctx.conn, text, severity)


def _sender(r):
    return f"{r.system}:{r.component} at {r.addr[0]}:{r.addr[1]}" if isinstance(
        r.addr, tuple) else f"{r.system}:{r.component} on {r.addr}"


def _handle(r, ctx):
    """One received message: from the robot (pose, heartbeat), a ground station, or dropped."""
    conn, sup, rec, clock = ctx.conn, ctx.sup, ctx.rec, ctx.clock
    kind = r.type
    if kind in POSE_MESSAGES or kind == "HEARTBEAT":
        if (r.system, r.component) != ctx.robot_id:
            conn.drop("not_the_robot", _sender(r))
            return
        if conn.peer is None:
            conn.pin(r.addr)  # udpin: the robot's address, for the whole run
            if ctx.progress:
                ctx.progress(f"serve: robot {_sender(r)}")
            ctx.next_hb = clock.now()  # answer at once: the robot may be waiting for it
        elif r.addr != conn.peer:
            if conn.signing is None or not conn.pinnable:
                conn.drop("robot_id_from_another_address", _sender(r))
                return
            # Signed with the key: it is the robot, come back from another address
            # (a reboot picks a new source port).
            conn.pin(r.addr)
            if ctx.progress:
                ctx.progress(f"serve: robot now at {_sender(r)} (signed)")
        if kind == "HEARTBEAT":
            t = clock.now()
            rec.event("heartbeat", t)
            sup.heartbeat(t)
            return
        _pose(r.msg, ctx)
    elif kind == "COMMAND_LONG":
        msg = r.msg
        if (r.system, r.component) not in ctx.ground_ids:
            conn.drop("command_not_from_a_ground_station", _sender(r))
            return
        if msg.target_system not in (0, SERVE_ID[0]) or msg.target_component not in (
                0, SERVE_ID[1]):
            conn.drop("command_for_another_system", _sender(r))
            return
        ack = 0 if msg.command == _MISSION_START else 3  # ACCEPTED, UNSUPPORTED
        if msg.command == _MISSION_START:
            t = clock.now()
            rec.event("start", t)
            sup.start(t)
        conn.send_to(conn.pack(conn.mav.command_ack_encode(msg.command, ack)), r.addr)
    else:
        conn.drop("unused_message", _sender(r))


def _pose(msg, ctx):
    conn, sup, rec, clock, writer = ctx.conn, ctx.sup, ctx.rec, ctx.clock, ctx.writer
    t_recv = ctx.last_pose = clock.now()
    stamp, pose = pose_from_message(msg)
    seq = rec.event("pose", t_recv, stamp_us=stamp, pose=list(pose))
    cpu0 = time.thread_time()
    reply = sup.pose(t_recv, stamp, pose)
    cpu = (time.thread_time() - cpu0) * clock.scale
    if reply is None:
        return
    t_sent = _send(conn, sup, reply, seq, t_recv, clock, writer, pose, ctx.robot_id)
    rec.event("sent", t_sent, t_recv=t_recv, t_sent=t_sent, cpu=cpu)
    sup.sent(t_recv, t_sent, cpu)
    if sup.started:
        origin = (sup.t0_stamp - sup.shift_us, int(round(sup.held * 1e6)))
        if origin != ctx.ref_origin:  # tell the robot (the SITL scores against it)
            ctx.ref_origin = origin
            for _ in range(3):
                send_statustext(conn, f"REF {origin[0]} {origin[1]}", 6)
    ctx.computes.add(t_sent - t_recv)
    ctx.ages.add(t_recv - reply.stamp_us * 1e-6)
    if sup.safe_due:  # a failsafe entered with this reply's timing: switch now
        now = clock.now()
        seq = rec.event("tick", now)
        reply = sup.tick(now)
        if reply is not None:
            _send(conn, sup, reply, seq, now, clock, writer, None, ctx.robot_id)


def _warm_up(scenario, config):
    """Load every compiled kernel of a reply before the link opens (a cold call can take
    tens of milliseconds, several periods; an empty cache, tens of seconds)."""
    sup = Supervisor(scenario, config)
    x, y, psi = scenario.initial.pose
    for k in range(3):
        sup.pose(1e-6 * (1 + k * 20000), 1 + k * 20000, (x, y, psi))


def _send(conn, sup, reply, seq, t_recv, clock, writer, pose, target):
    send_forces(conn, reply.stamp_us, reply.forces, sup.f_max, target=target)
    t_sent = clock.now()
    if writer is not None:
        compute = t_sent - t_recv
        writer.write("/bsrtrack/period", {
            "seq": seq, "stamp_us": reply.stamp_us, "t_recv": t_recv, "t_sent": t_sent,
            "compute": compute,
            "age": t_recv - reply.stamp_us * 1e-6 if pose is not None else math.nan,
            "late": pose is not None and compute > sup.config.deadline * sup.h,
            "mode": reply.mode, "failsafe": list(reply.active), "tracking": reply.tracking,
            "t_ref": reply.t_ref,
            "reference": reply.reference if reply.reference is not None else [],
            "pose": list(pose) if pose is not None else [],
            "forces": reply.forces, "controls": reply.forces / sup.f_max,
            "internals": reply.internals})
    return t_sent


def _report(conn, sup, writer, progress, t_start):
    """STATUSTEXT, log event and progress line for each new transition."""
    while sup.transitions:
        tr = sup.transitions.pop(0)
        send_statustext(conn, tr.text, 4 if tr.action == "enter" else 6)
        if writer is not None:
            writer.write("/bsrtrack/event", {"t": tr.t, "cause": tr.cause, "action": tr.action,
                                             "since": tr.since, "detail": tr.detail,
                                             "text": tr.text})
        if progress:
            progress(f"  t = {tr.t - t_start:.3f} s: {tr.text}"
                     + (f" ({tr.detail})" if tr.detail else ""))
    while sup.notes:
        note = sup.notes.pop(0)
        send_statustext(conn, "TIME BASE relocated", 4)
        if progress:
            progress(f"  {note}")


def _report_drops(ctx, now):
    """At most once a second: what was dropped since the last report, and from whom."""
    conn = ctx.conn
    if conn is None:
        return
    new = {k: v - ctx.reported.get(k, 0) for k, v in conn.dropped.items()
           if v > ctx.reported.get(k, 0)}
    if not new:
        return
    ctx.reported = dict(conn.dropped)
    senders = {k: conn.last_dropped.get(k, "") for k in new}
    if ctx.writer is not None:
        ctx.writer.write("/bsrtrack/link", {"t": now, "dropped": new, "senders": senders,
                                            "total": dict(conn.dropped)})
    if ctx.progress:
        ctx.progress(f"  t = {now - ctx.t_start:.3f} s: dropped "
                     + ", ".join(f"{n} {k} (last from {senders[k]})" for k, n in new.items()))


def _summary(sup, stop, computes, ages, conn):
    c = sup.counts
    return {"stopped": stop, "poses": c["poses"], "stale": c["stale"], "ahead": c["ahead"],
            "relocations": c["relocations"], "replies": c["replies"],
            "deadline_misses": c["late"],
            "deadline_miss_rate": c["late"] / c["replies"] if c["replies"] else 0.0,
            "compute_overruns": c["overruns"],
            "compute_s": computes.summary(), "pose_age_s": ages.summary(),
            "dropped": dict(conn.dropped) if conn is not None else {},
            "mode": sup.mode}
