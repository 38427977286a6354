"""``bsrtrack serve``: the scenario's controller in real time over MAVLink.

One thread, one loop: each pose message is answered at once by one control
step (`failsafe.Supervisor.pose`), timed by the pose's own stamp; a
watchdog runs at the control rate (`Supervisor.tick`) and heartbeats go out
at 1 Hz.  Every event and every reply goes to the MCAP log with its timing.
"""

import math

from .clock import Clock
from .failsafe import FailsafeConfig, Supervisor
from .link import (
    POSE_MESSAGES,
    SERVE_ID,
    open_link,
    pose_from_message,
    send_forces,
    send_heartbeat,
    send_statustext,
    wait_readable,
)

__all__ = ["serve", "SERVE_TOPICS"]

SERVE_TOPICS = ("/bsrtrack/meta", "/bsrtrack/input", "/bsrtrack/period", "/bsrtrack/event")
_MISSION_START = 300  # MAV_CMD_MISSION_START
#: STATUSTEXT sent when the scenario's duration is over.
DONE_TEXT = "DONE reference finished"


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


def serve(scenario, link, *, log=None, config=None, start_on_command=False, start_after=None,
          time_scale=1.0, idle_stop=None, progress=None, overwrite=False, foxglove=None):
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
        Start the reference at a COMMAND_LONG MAV_CMD_MISSION_START instead
        of the first good pose.
    start_after : float, optional
        Start the reference at the first good pose this many (scaled)
        seconds after serve starts.
    time_scale : float
        Simulated seconds per wall second, shared with a SITL (`Clock`).
    idle_stop : float, optional
        Stop after this many wall-clock seconds without a pose, once poses
        have come (None: wait until the duration is over or SIGINT).
    progress : callable, optional
        Receives one line per failsafe transition and at the end.

    Returns
    -------
    dict
        Summary: why it stopped, counts, deadline misses, compute and pose
        age percentiles [s], failsafe transitions.
    """
    from .. import __version__
    config = config or FailsafeConfig()
    _warm_up(scenario, config)
    clock = Clock(time_scale)
    start_at = None if start_after is None else clock.now() + float(start_after)
    sup = Supervisor(scenario, config, start_on_command, start_at=start_at)
    writer = None
    if log is not None or foxglove is not None:
        from .mcaplog import LogWriter
        writer = LogWriter(log, SERVE_TOPICS, overwrite=overwrite, live=foxglove)
        writer.write("/bsrtrack/meta", {
            "kind": "serve", "version": __version__, "scenario": scenario.to_dict(),
            "config": config.to_dict(),
            "options": {"link": str(link), "start_on_command": bool(start_on_command),
                        "start_at": start_at,
                        "time_scale": clock.scale, "period": sup.h}})
    conn = None
    rec = _Recorder(sup, writer)
    h = sup.h
    computes, ages = [], []
    stop = "completed"
    try:
        conn = open_link(link, SERVE_ID)
        if progress:
            progress(f"serve: {scenario.name} listening on {link}")
        t_begin = last_pose = clock.now()
        next_tick = t_begin + h
        next_hb = t_begin
        while not sup.done:
            # Messages first: after a stall, poses waiting in the socket did arrive.
            msg = conn.recv_msg()
            if msg is not None:
                last_pose = _handle(msg, conn, sup, rec, clock, writer, computes, ages,
                                    last_pose)
                _report(conn, sup, writer, progress)
                continue
            now = clock.now()
            if now >= next_hb:
                send_heartbeat(conn, robot=False, ok=not sup.active)
                next_hb += 1.0
            expiry = sup.expiry()
            if now >= next_tick or now > expiry:
                seq = rec.event("tick", now)
                reply = sup.tick(now)
                if reply is not None:
                    _send(conn, sup, reply, seq, now, clock, writer, None)
                _report(conn, sup, writer, progress)
                if now >= next_tick:
                    next_tick += h
                    if next_tick < now:  # fell behind by more than a period: re-phase
                        next_tick = now + h
                expiry = sup.expiry()
            if (idle_stop is not None and sup.last_stamp is not None
                    and clock.wall(now - last_pose) > idle_stop):
                stop = f"no pose for {idle_stop:g} s"
                break
            wake = min(next_tick, next_hb, expiry + 1e-6)
            wait_readable(conn, clock.wall(wake - clock.now()))
        for _ in range(3):  # the SITL stops at this; three in case of packet loss
            send_statustext(conn, DONE_TEXT, 6)
    except KeyboardInterrupt:
        stop = "interrupted"
    finally:
        if conn is not None:
            _report(conn, sup, writer, progress)
            try:
                conn.close()
            except OSError:
                pass
        if writer is not None:
            writer.close()
    summary = _summary(sup, stop, computes, ages)
    if progress:
        progress(f"serve: {stop}; {summary['replies']} replies, "
                 f"{summary['deadline_misses']} late ({summary['deadline_miss_rate']:.3%})")
    return summary


def _handle(msg, conn, sup, rec, clock, writer, computes, ages, last_pose):
    """One received message; returns the time of the last pose."""
    kind = msg.get_type()
    if kind in POSE_MESSAGES:
        t_recv = last_pose = clock.now()
        stamp, pose = pose_from_message(msg)
        seq = rec.event("pose", t_recv, stamp_us=stamp, pose=list(pose))
        reply = sup.pose(t_recv, stamp, pose)
        if reply is not None:
            t_sent = _send(conn, sup, reply, seq, t_recv, clock, writer, pose)
            rec.event("sent", t_sent, t_recv=t_recv, t_sent=t_sent)
            sup.sent(t_recv, t_sent)
            computes.append(t_sent - t_recv)
            ages.append(t_recv - stamp * 1e-6)
            if sup.safe_due:  # the reply was late: switch now, not at the next pose
                now = clock.now()
                seq = rec.event("tick", now)
                reply = sup.tick(now)
                if reply is not None:
                    _send(conn, sup, reply, seq, now, clock, writer, None)
    elif kind == "HEARTBEAT":
        t = clock.now()
        rec.event("heartbeat", t)
        sup.heartbeat(t)
    elif kind == "COMMAND_LONG" and msg.command == _MISSION_START:
        t = clock.now()
        rec.event("start", t)
        sup.start(t)
        conn.mav.command_ack_send(_MISSION_START, 0)  # MAV_RESULT_ACCEPTED
    return last_pose


def _warm_up(scenario, config):
    """Load every compiled kernel of a reply before the first pose (a cold call can take
    tens of milliseconds, several periods)."""
    sup = Supervisor(scenario, config)
    x, y, psi = scenario.initial.pose
    for k in range(3):
        sup.pose(0.0, 1 + k * 20000, (x, y, psi))


def _send(conn, sup, reply, seq, t_recv, clock, writer, pose):
    send_forces(conn, reply.stamp_us, reply.forces, sup.f_max)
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


def _report(conn, sup, writer, progress):
    """STATUSTEXT, log event and progress line for each new transition."""
    while sup.transitions:
        tr = sup.transitions.pop(0)
        send_statustext(conn, tr.text, 4 if tr.action == "enter" else 6)
        if writer is not None:
            writer.write("/bsrtrack/event", {"t": tr.t, "cause": tr.cause, "action": tr.action,
                                             "since": tr.since, "detail": tr.detail,
                                             "text": tr.text})
        if progress:
            progress(f"  t = {tr.t:.3f} s: {tr.text}" + (f" ({tr.detail})" if tr.detail else ""))


def _summary(sup, stop, computes, ages):
    from .report import percentiles
    c = sup.counts
    return {"stopped": stop, "poses": c["poses"], "stale": c["stale"], "replies": c["replies"],
            "deadline_misses": c["late"],
            "deadline_miss_rate": c["late"] / c["replies"] if c["replies"] else 0.0,
            "compute_s": percentiles(computes), "pose_age_s": percentiles(ages),
            "mode": sup.mode}
