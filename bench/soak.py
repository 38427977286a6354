"""Soak: serve against the SITL for 10 simulated minutes with network and camera faults.

    python bench/soak.py --out bsrtrack-results/soak [--duration 600] [--time-scale 1]

Runs ``bsrtrack serve`` and ``bsrtrack sitl`` on 127.0.0.1 (two processes,
one clock) on ``adrc-plus-circle`` with 5% packet loss each way, 0-20 ms of
one-way jitter, and two camera blackouts; then writes the serve log's report
(deadline misses, latency distribution, every failsafe entry and exit, the
true tracking error from the SITL's log), replays the log (forces must be
bit-identical) and records the machine's load while it ran.
"""

import argparse
import json
import os
import sys
import time
from pathlib import Path


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="bsrtrack-results/soak")
    p.add_argument("--duration", type=float, default=600.0, help="simulated seconds")
    p.add_argument("--time-scale", type=float, default=1.0)
    p.add_argument("--figure", help="also save the figure here (e.g. docs/figures/soak.png)")
    p.add_argument("--markdown", help="also write the report here (e.g. docs/soak.md)")
    args = p.parse_args(argv)
    from bsrtrack.deploy.loopback import run_loopback
    from bsrtrack.deploy.report import replay_log, write_report

    d = args.duration
    blackouts = [f"{0.35 * d:g}:{0.35 * d + 2.0:g}", f"{0.7 * d:g}:{0.7 * d + 3.0:g}"]
    sitl_args = ["--loss", "0.05", "--jitter", "0.02", "--fault-seed", "1"]
    for b in blackouts:
        sitl_args += ["--blackout", b]
    out = Path(args.out)
    load0 = os.getloadavg()
    t0 = time.time()
    r = run_loopback("adrc-plus-circle", out, overrides=[f"simulation.duration={d:g}"],
                     time_scale=args.time_scale, sitl_args=sitl_args)
    wall = time.time() - t0
    load1 = os.getloadavg()
    rep = write_report(r["serve_log"], out / "report", sitl=r["sitl_log"], overwrite=True)
    replay = replay_log(r["serve_log"])
    info = {"duration": d, "time_scale": args.time_scale, "wall_s": wall,
            "loadavg_start": load0, "loadavg_end": load1, "cpus": os.cpu_count(),
            "faults": sitl_args, "rc": [r["rc_serve"], r["rc_sitl"]], "replay": replay,
            "sitl_link": r["sitl"]["link"] if r["sitl"] else None}
    (out / "soak.json").write_text(json.dumps(info, indent=2) + "\n")
    if args.figure:
        import shutil
        shutil.copyfile(out / "report" / "serve-log.png", args.figure)
    if args.markdown:
        Path(args.markdown).write_text(_markdown(out, info, rep, blackouts, argv_line(args)))
    print(json.dumps({k: rep[k] for k in ("replies", "deadline_misses", "deadline_miss_rate",
                                          "compute_s", "pose_age_s", "ed_ss",
                                          "all_within_period")}, indent=2))
    print(f"{len(rep['failsafe_transitions'])} failsafe transitions; replay identical: "
          f"{replay['identical']}; wall {wall:.0f} s; load {load0} -> {load1}")
    return 0 if replay["identical"] and r["rc_sitl"] in (0, 3) else 1


def argv_line(args):
    line = f"python bench/soak.py --duration {args.duration:g} --time-scale {args.time_scale:g}"
    return line + (f" --figure {args.figure}" if args.figure else "") + (
        f" --markdown {args.markdown}" if args.markdown else "")


def _markdown(out, info, rep, blackouts, command):
    """docs/soak.md: how it ran, on what load, and the log report."""
    link = info["sitl_link"]
    rtt = link["reply_rtt_s"]
    body = (out / "report" / "REPORT.md").read_text().split("\n", 2)[2]
    body = body.replace("## Failsafe transitions", "## Every failsafe entry and exit\n\n"
                        "Times are the serve clock (the machine's monotonic clock) [s].")
    entries = [t for t in rep["failsafe_transitions"] if t["action"] == "enter"]
    causes = sorted({t["cause"] for t in entries})
    return f"""# Soak: {info['duration'] / 60:g} simulated minutes of serve against the SITL, with faults

Command: `{command}`
(serve and sitl as two processes on 127.0.0.1, time scale {info['time_scale']:g};
`adrc-plus-circle` for {info['duration']:g} s; 5% packet loss each way, one-way
delay U(0, 20 ms) each way, camera blackouts {', '.join(blackouts)} s of the
SITL's clock; default failsafe settings).

Machine: {info['cpus']} cores;
1-minute load average {info['loadavg_start'][0]:.1f} at the start and
{info['loadavg_end'][0]:.1f} at the end.  Wall time {info['wall_s']:.0f} s; exit
codes serve {info['rc'][0]}, sitl {info['rc'][1]}; `bsrtrack replay` of the log:
{info['replay']['replies']} messages (pose replies and watchdog safe outputs),
forces bit-identical: {info['replay']['identical']}.

Robot side (the SITL's count): {link['poses_sent']} poses sent,
{link['packets_lost_out']} packets lost on the way out and
{link['packets_lost_in']} on the way back; reply round trip (pose sent to its
command applied) p50 / p95 / p99 / max = {rtt['p50'] * 1e3:.1f} /
{rtt['p95'] * 1e3:.1f} / {rtt['p99'] * 1e3:.1f} / {rtt['max'] * 1e3:.1f} ms: with
0-20 ms each way most commands arrive after the SITL's 5 ms wait and act one
period late.  A reply is late when it leaves more than 5 ms (a quarter
period) after its pose was received.  {len(entries)} failsafe entries
({', '.join(causes) or 'none'}): the blackouts, and runs of three or more
periods without a good pose from loss and reordering (a pose overtaken by a
newer one is dropped).  The true tracking error is the SITL's position at
each pose's instant against the reference serve used for that pose.

{body}"""


if __name__ == "__main__":
    sys.exit(main())
