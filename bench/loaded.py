"""serve against the SITL on a loaded machine: tracking next to the offline run.

    python bench/loaded.py [--duration 90] [--out bsrtrack-results/loaded] [--busy N]

Starts ``--busy`` (default: one per core) busy-loop processes at normal
priority, then runs ``bsrtrack serve`` and ``bsrtrack sitl`` on 127.0.0.1 in
real time (time scale 1) on ``adrc-plus-circle`` for ``--duration`` seconds,
and compares the true tracking error (the SITL's position against the
reference serve used) with the offline `simulate` of the same scenario and
seed: the mean e_d over the final window, and the RMS e_d of the whole run.
Prints one JSON record, with the load averages before and after.
"""

import argparse
import json
import multiprocessing
import os
import subprocess
import sys
import time
from pathlib import Path


def _spin():
    while True:
        pass


def busy(n):
    """``n`` busy-loop processes (daemons: they end with this one)."""
    ctx = multiprocessing.get_context("fork")
    procs = [ctx.Process(target=_spin, daemon=True) for _ in range(n)]
    for p in procs:
        p.start()
    return procs


def measure(duration=90.0, out="bsrtrack-results/loaded", n_busy=None, time_scale=1.0):
    """The loaded loopback run and the offline run; a dict of both errors and their ratios."""
    import math

    import bsrtrack as bt
    from bsrtrack.deploy.loopback import run_loopback
    from bsrtrack.deploy.report import summarize_log
    sets = [f"simulation.duration={duration:g}"]
    off = bt.simulate(bt.load_scenario("adrc-plus-circle", sets), progress=None).metrics
    subprocess.run([sys.executable, "-m", "bsrtrack", "warm-up", "adrc-plus-circle"],
                   check=True, capture_output=True)  # compiled before the load starts
    n_busy = os.cpu_count() if n_busy is None else n_busy
    load0 = os.getloadavg()
    procs = busy(n_busy)
    try:
        time.sleep(2.0)  # the load is on before serve starts
        r = run_loopback("adrc-plus-circle", Path(out), overrides=sets, time_scale=time_scale)
        load1 = os.getloadavg()
    finally:
        for p in procs:
            p.terminate()
            p.join()
    s = summarize_log(r["serve_log"], r["sitl_log"])
    sitl = r["sitl"]["metrics"] if r["sitl"] else {}
    rec = {"duration": duration, "time_scale": time_scale, "busy_processes": n_busy,
           "cpus": os.cpu_count(), "loadavg_before": load0, "loadavg_end": load1,
           "rc": [r["rc_serve"], r["rc_sitl"]], "stopped": (r["serve"] or {}).get("stopped"),
           "ed_ss": s["ed_ss"], "ed_ss_offline": off["ed_ss"],
           "ed_rmse": sitl.get("ed_rmse"), "ed_rmse_offline": off["ed_rmse"],
           "deadline_miss_rate": s["deadline_miss_rate"], "compute_s": s["compute_s"],
           "failsafe_entries": sum(1 for t in s["failsafe_transitions"]
                                   if t["action"] == "enter"),
           "causes": sorted({t["cause"] for t in s["failsafe_transitions"]})}
    for k in ("ed_ss", "ed_rmse"):
        a, b = rec[k], rec[f"{k}_offline"]
        rec[f"{k}_ratio"] = a / b if a is not None and b and math.isfinite(a) else None
    return rec


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=90.0)
    p.add_argument("--out", default="bsrtrack-results/loaded")
    p.add_argument("--busy", type=int, default=None, help="busy processes (default: cores)")
    args = p.parse_args(argv)
    rec = measure(args.duration, args.out, args.busy)
    print(json.dumps(rec, indent=2))
    ok = rec["ed_ss_ratio"] is not None and rec["ed_ss_ratio"] <= 1.5
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
