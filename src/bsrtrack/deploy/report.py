"""``bsrtrack log-report`` and ``bsrtrack replay``: what a serve log says, and proof it is whole."""

import math
import struct

import numpy as np

from ..errors import BsrtrackError
from .failsafe import ADVISORY, FailsafeConfig, Supervisor
from .mcaplog import read_log

__all__ = ["summarize_log", "replay_log", "write_report", "percentiles"]


def _serve_log(path):
    topics = read_log(path)
    meta = topics.get("/bsrtrack/meta")
    if not meta:
        raise BsrtrackError(f"{path} is not a serve log (no /bsrtrack/meta); sitl logs are "
                            "read with --sitl")
    return meta[0], topics


def percentiles(values):
    """p50, p95, p99, max and count of the finite values (None if there are none)."""
    a = np.asarray([v for v in values if v is not None and math.isfinite(v)])
    if a.size == 0:
        return None
    return {"p50": float(np.percentile(a, 50)), "p95": float(np.percentile(a, 95)),
            "p99": float(np.percentile(a, 99)), "max": float(a.max()), "n": int(a.size)}


def summarize_log(path, sitl=None):
    """Summary of a serve log (and of the SITL's log of the same run, if given).

    Returns a dict: counts; deadline misses (replies later than the
    deadline); compute time, pose age and pose inter-arrival percentiles
    [s]; every failsafe entry and exit with ``latency`` (the first reply of
    the new state minus when its condition began) [s]; the measured-pose
    tracking error; with ``sitl``, the true one and the SITL's link stats.
    """
    meta, topics = _serve_log(path)
    h = meta["options"]["period"]
    periods = topics.get("/bsrtrack/period", [])
    events = topics.get("/bsrtrack/event", [])
    inputs = topics.get("/bsrtrack/input", [])
    pose_in = [e for e in inputs if e["kind"] == "pose"]
    replies = [p for p in periods if p["pose"]]
    late = sum(1 for p in replies if p["late"])
    arrivals = np.diff([e["t"] for e in pose_in]) if len(pose_in) > 1 else []
    transitions = []
    for ev in events:
        if ev["cause"] in ADVISORY:  # reported, no safe output: its STATUSTEXT is the switch
            first, start = {"t_sent": ev["t"]}, ev["since"]
        elif ev["action"] == "enter":
            first = next((p for p in periods if not p["tracking"] and p["t_sent"] >= ev["t"]),
                         None)
            start = ev["since"]
        else:
            first = next((p for p in periods if p["t_sent"] >= ev["t"]), None)
            start = ev["t"]
        switch = first["t_sent"] - start if first is not None else None
        transitions.append({"t": ev["t"], "cause": ev["cause"], "action": ev["action"],
                            "since": ev["since"], "switch_latency": switch,
                            "within_period": switch is not None and switch <= h,
                            "detail": ev["detail"]})
    tracked = [p for p in periods if p["tracking"]]
    ed_meas = [math.hypot(p["reference"][0] - p["pose"][0], p["reference"][1] - p["pose"][1])
               for p in tracked]
    duration = meta["scenario"].get("simulation", {}).get("duration", 150.0)
    window = meta["scenario"].get("simulation", {}).get("steady_window", 30.0)
    ss = [e for e, p in zip(ed_meas, tracked, strict=True) if p["t_ref"] >= duration - window]
    t_start = meta["options"].get("t_start", periods[0]["t_recv"] if periods else 0.0)
    out = {
        "log": str(path), "scenario": meta["scenario"].get("name"), "period": h,
        "t_start": t_start,
        "time_scale": meta["options"]["time_scale"], "poses": len(pose_in),
        "replies": len(replies), "tracking_replies": len(tracked),
        "safe_replies": sum(1 for p in periods if not p["tracking"]),
        "deadline": meta["config"]["deadline"] * h, "deadline_misses": late,
        "deadline_miss_rate": late / len(replies) if replies else 0.0,
        "compute_s": percentiles(p["compute"] for p in replies),
        "pose_age_s": percentiles(p["age"] for p in replies),
        "pose_interarrival_s": percentiles(arrivals),
        "failsafe_transitions": transitions,
        "all_within_period": all(t["within_period"] for t in transitions),
        "ed_measured_ss": float(np.mean(ss)) if ss else None,
    }
    if sitl is not None:
        st = read_log(sitl).get("/sitl/period", [])
        eds = _true_errors(tracked, st)
        ss = [e for t_ref, e, _ in eds if t_ref >= duration - window]
        out["ed_ss"] = float(np.mean(ss)) if ss else None
        out["ed_true_max"] = float(max(e for _, e, _ in eds)) if eds else None
        out["sitl_on_time_rate"] = (sum(1 for r in st if r["on_time"]) / len(st)) if st else None
    return out


def _true_errors(tracked, sitl_periods):
    """``(t_ref, e_d, t_sent)`` of each pose the controller tracked: the SITL's true position at
    the pose's instant against the reference the controller used for it (matched by
    stamp), as ``simulate`` defines e_d."""
    from collections import defaultdict, deque
    by_stamp = defaultdict(deque)  # a robot clock that steps back repeats stamps: in order
    for p in tracked:
        by_stamp[p["stamp_us"]].append(p)
    out = []
    for r in sitl_periods:
        q = by_stamp.get(r["stamp_us"])
        p = q.popleft() if q else None
        if p is not None:
            out.append((p["t_ref"], math.hypot(p["reference"][0] - r["state"][0],
                                               p["reference"][1] - r["state"][1]),
                        p["t_sent"]))
    return out


def _bits(values):
    return tuple(struct.pack("<d", float(v)) for v in values)


def replay_log(path):
    """Re-run the supervisor and controller on a serve log's events.

    Every logged input (poses with their stamps and receive times, ticks,
    heartbeats, start commands, reply timings) is fed in order to a fresh
    `Supervisor` built from the logged scenario and configuration; every
    reply must carry the same forces, bit for bit, and every failsafe
    transition must repeat at the same time.

    Returns
    -------
    dict
        ``replies`` compared, ``identical`` (all forces equal bit for bit),
        ``transitions`` compared, ``first_mismatch`` (None when identical).
    """
    from ..scenario import scenario_from_dict
    meta, topics = _serve_log(path)
    scenario = scenario_from_dict(meta["scenario"])
    sup = Supervisor(scenario, FailsafeConfig(**meta["config"]),
                     meta["options"]["start_on_command"],
                     start_at=meta["options"].get("start_at"))
    logged = {p["seq"]: p for p in topics.get("/bsrtrack/period", [])}
    events = topics.get("/bsrtrack/event", [])
    n_rep, mismatch, transitions = 0, None, []
    for ev in sorted(topics.get("/bsrtrack/input", []), key=lambda e: e["seq"]):
        kind, t = ev["kind"], ev["t"]
        reply = None
        if kind == "pose":
            reply = sup.pose(t, ev["stamp_us"], ev["pose"])
        elif kind == "tick":
            reply = sup.tick(t)
        elif kind == "heartbeat":
            sup.heartbeat(t)
        elif kind == "start":
            sup.start(t)
        elif kind == "sent":
            sup.sent(ev["t_recv"], ev["t_sent"], ev.get("cpu"))
        transitions.extend(sup.transitions)
        sup.transitions.clear()
        want = logged.get(ev["seq"]) if kind in ("pose", "tick") else None
        if (reply is None) != (want is None):
            mismatch = mismatch or f"event {ev['seq']} ({kind}): reply {reply is not None}, " \
                                   f"logged {want is not None}"
            continue
        if reply is None:
            continue
        n_rep += 1
        if _bits(reply.forces) != _bits(want["forces"]) or reply.tracking != want["tracking"]:
            mismatch = mismatch or (f"event {ev['seq']} ({kind}): forces {reply.forces.tolist()} "
                                    f"!= logged {want['forces']}")
    got = [(tr.t, tr.cause, tr.action) for tr in transitions]
    exp = [(e["t"], e["cause"], e["action"]) for e in events]
    if got != exp and mismatch is None:
        mismatch = f"failsafe transitions differ: replay {got[:3]}..., log {exp[:3]}..."
    if n_rep != len(logged) and mismatch is None:
        mismatch = f"{n_rep} replies replayed, {len(logged)} logged"
    return {"log": str(path), "replies": n_rep, "transitions": len(got),
            "identical": mismatch is None, "first_mismatch": mismatch}


def write_report(path, out=None, sitl=None, figures=True, overwrite=False):
    """``summary.json``, ``REPORT.md`` and ``serve-log.png`` of a serve log.

    Written as a whole into ``out`` (`bsrtrack.io.results_dir`; None:
    ``bsrtrack-results/LOG-report/<timestamp>/``).  Returns the summary.
    """
    from pathlib import Path

    from ..io import atomic_write_json, atomic_write_text, results_dir
    s = summarize_log(path, sitl)
    with results_dir(out, label=f"{Path(path).stem}-report", overwrite=overwrite) as staging:
        atomic_write_json(staging / "summary.json", s)
        atomic_write_text(staging / "REPORT.md", _markdown(s))
        if figures:
            _figures(path, staging, sitl)
    return s


def _fmt_ms(d):
    if not d:
        return "n/a"
    return " / ".join(f"{d[k] * 1e3:.2f}" for k in ("p50", "p95", "p99", "max"))


def _markdown(s):
    lines = [f"# serve log {s['log']}", "",
             f"Scenario `{s['scenario']}`, period {s['period'] * 1e3:g} ms, time scale "
             f"{s['time_scale']:g}.", "",
             "| quantity | value |", "|---|---|",
             f"| poses received | {s['poses']} |", f"| replies | {s['replies']} |",
             f"| safe-output messages | {s['safe_replies']} |",
             f"| deadline [ms] | {s['deadline'] * 1e3:g} |",
             f"| deadline misses | {s['deadline_misses']} ({s['deadline_miss_rate']:.4%}) |",
             f"| compute p50/p95/p99/max [ms] | {_fmt_ms(s['compute_s'])} |",
             f"| pose age p50/p95/p99/max [ms] | {_fmt_ms(s['pose_age_s'])} |",
             f"| pose inter-arrival p50/p95/p99/max [ms] | {_fmt_ms(s['pose_interarrival_s'])} |"]
    if s.get("ed_measured_ss") is not None:
        lines.append(f"| e_d from measured poses, final window [m] | {s['ed_measured_ss']:.5f} |")
    if s.get("ed_ss") is not None:
        lines.append(f"| e_d true (SITL), final window [m] | {s['ed_ss']:.5f} |")
    lines += ["", "## Failsafe transitions", "",
              "| t [s since start] | cause | action | switch latency [ms] | within a period "
              "| detail |",
              "|---|---|---|---|---|---|"]
    for tr in s["failsafe_transitions"]:
        lat = "n/a" if tr["switch_latency"] is None else f"{tr['switch_latency'] * 1e3:.2f}"
        lines.append(f"| {tr['t'] - s['t_start']:.3f} | {tr['cause']} | {tr['action']} | {lat} | "
                     f"{'yes' if tr['within_period'] else 'NO'} | {tr['detail']} |")
    return "\n".join(lines) + "\n"


def _figures(path, out, sitl=None):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..io import atomic_savefig
    meta, topics = _serve_log(path)
    periods = topics.get("/bsrtrack/period", [])
    events = topics.get("/bsrtrack/event", [])
    tracked = [p for p in periods if p["tracking"]]
    t0 = periods[0]["t_recv"] if periods else 0.0
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5), layout="constrained")
    ax = axes[0, 0]
    if tracked:
        ref = np.array([p["reference"][:2] for p in tracked])
        pose = np.array([p["pose"][:2] for p in tracked])
        ax.plot(ref[:, 1], ref[:, 0], "k--", lw=1, label="reference")
        ax.plot(pose[:, 1], pose[:, 0], lw=1, label="pose received")
    ax.set(xlabel="y (east) [m]", ylabel="x (north) [m]", title="path")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="upper right", fontsize=8)
    ax = axes[0, 1]
    t = np.array([p["t_sent"] - t0 for p in periods])
    f = np.array([p["forces"] for p in periods])
    if len(t):
        for i in range(4):
            ax.plot(t, f[:, i], lw=0.6, label=f"f{i + 1}")
    _shade(ax, events, t0)
    ax.set(xlabel="serve time [s]", ylabel="force [N]", title="propeller forces (failsafe shaded)")
    ax.legend(loc="upper right", fontsize=8, ncol=4)
    ax = axes[1, 0]
    comp = np.array([p["compute"] for p in periods if p["pose"]]) * 1e3
    age = np.array([p["age"] for p in periods if p["pose"]]) * 1e3
    if comp.size:
        bins = np.linspace(0, max(np.percentile(age, 99.9), comp.max(), 1e-3) * 1.05, 80)
        ax.hist(age, bins=bins, alpha=0.6, label="pose age at receipt")
        ax.hist(comp, bins=bins, alpha=0.6, label="receipt to reply")
        ax.axvline(meta["config"]["deadline"] * meta["options"]["period"] * 1e3, color="r",
                   lw=1, label="deadline")
        ax.set_yscale("log")
    ax.set(xlabel="[ms]", ylabel="replies", title="timing")
    ax.legend(fontsize=8)
    ax = axes[1, 1]
    if tracked:
        tr = np.array([p["t_sent"] - t0 for p in tracked])
        ed = [math.hypot(p["reference"][0] - p["pose"][0], p["reference"][1] - p["pose"][1])
              for p in tracked]
        ax.semilogy(tr, ed, lw=0.6, label="from poses received")
    if sitl is not None:
        eds = _true_errors(tracked, read_log(sitl).get("/sitl/period", []))
        if eds:
            ax.semilogy([t - t0 for _, _, t in eds], [e for _, e, _ in eds], lw=0.6,
                        label="true (SITL state at the pose's instant)")
    _shade(ax, events, t0)
    ax.set(xlabel="time [s]", ylabel="e_d [m]", title="distance error")
    ax.legend(fontsize=8)
    atomic_savefig(fig, out / "serve-log.png", dpi=110)
    plt.close(fig)


def _shade(ax, events, t0):
    start = {}
    for ev in events:
        if ev["action"] == "enter":
            start.setdefault(ev["cause"], ev["t"])
        elif ev["cause"] in start:
            ax.axvspan(start.pop(ev["cause"]) - t0, ev["t"] - t0, color="orange", alpha=0.25,
                       lw=0)
