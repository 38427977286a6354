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
    print(json.dumps({k: rep[k] for k in ("replies", "deadline_misses", "deadline_miss_rate",
                                          "compute_s", "pose_age_s", "ed_ss",
                                          "all_within_period")}, indent=2))
    print(f"{len(rep['failsafe_transitions'])} failsafe transitions; replay identical: "
          f"{replay['identical']}; wall {wall:.0f} s; load {load0} -> {load1}")
    return 0 if replay["identical"] and r["rc_sitl"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
