"""Peak memory of long runs against the estimate the memory check makes.

    python bench/memory.py [--steps 1000000] [--path simulate|cli] [SCENARIO ...]

Each measurement runs in a fresh process: import, one short run (the
kernels compile and the allocator settles), then the resident set (VmRSS)
is read, the long run made, and its peak (VmHWM, the kernel's high-water
mark) read.  Measured = peak - resident before; the estimate is
`bsrtrack.simulation.check_memory` for the same scenario.  ``--path cli``
measures the whole of ``bsrtrack run --no-figures`` (the run and the
results folder), ``--path figures`` that of ``bsrtrack run`` with its
figures, instead of `simulate` alone.
"""

import argparse
import json
import subprocess
import sys

SCENARIOS = ("paper-circle", "paper-straight", "adrc-plus-circle", "tuned-adrc",
             "mission", "csv")

#: A mission (a lawnmower survey, then a station keep: shaped, its corners
#: being curvature steps), written by the child as a scenario file.
_MISSION = """[trajectory]
kind = "mission"
[[trajectory.parts]]
kind = "lawnmower"
width = 4.0
height = 2.0
spacing = 1.0
turn_radius = 0.4
[[trajectory.parts]]
kind = "station"
points = [[0.0, 2.0]]
dwell = 60.0
"""


def _vm(key):
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024
    raise RuntimeError(f"no {key} in /proc/self/status")


def overrides(name, steps, tmp):
    """(scenario, overrides) for one of `SCENARIOS` at ``steps`` control periods
    (files it needs written into the folder ``tmp``)."""
    duration = [f"simulation.duration={steps * 0.02:g}"]
    if name == "mission":
        path = f"{tmp}/mission.toml"
        with open(path, "w") as fh:
            fh.write(_MISSION)
        return path, duration
    if name == "csv":
        import numpy as np
        t = np.arange(0.0, steps * 0.02 + 10, 1.0)
        path = f"{tmp}/ref.csv"
        np.savetxt(path, np.c_[t, np.cos(0.01 * t), np.sin(0.01 * t)], delimiter=",",
                   header="t,x,y", comments="", fmt="%.17g")
        return "paper-circle", [f"trajectory={{kind='csv', path='{path}'}}"] + duration
    return name, duration


def child(name, steps, path):
    """Measure in this process (the child); print one JSON line."""
    import tempfile

    import bsrtrack as bt
    from bsrtrack.simulation import check_memory
    with tempfile.TemporaryDirectory() as tmp:
        scen, sets = overrides(name, steps, tmp)
        sc = bt.load_scenario(scen, sets)
        from bsrtrack.results import TRACE_ROW_GROUP
        est = check_memory(sc, 1, write_rows=0 if path == "simulate" else TRACE_ROW_GROUP)
        # The short run is long enough to shape the mission (its imports are made).
        for i, s in enumerate((sets[:-1] + ["simulation.duration=300"], sets)):
            before = _vm("VmRSS")  # of the long run: after the short one
            if path == "simulate":
                bt.simulate(bt.load_scenario(scen, s), progress=None)
                continue
            from bsrtrack.cli import main
            rc = main(["run", scen, *[a for o in s for a in ("--set", o)], "--out",
                       f"{tmp}/out{i}", *(["--no-figures"] if path == "cli" else [])])
            assert rc in (0, 3), rc  # tracking or lost
        peak = _vm("VmHWM")
    print(json.dumps({"scenario": name, "steps": steps, "path": path, "estimate": est,
                      "measured": peak - before, "ratio": est / (peak - before)}))


def measure(name, steps, path="simulate"):
    """Run `child` in a fresh interpreter; its JSON record."""
    out = subprocess.run([sys.executable, __file__, "--child", name, "--steps", str(steps),
                          "--path", path], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("scenarios", nargs="*", default=list(SCENARIOS))
    p.add_argument("--steps", type=int, default=1_000_000)
    p.add_argument("--path", choices=("simulate", "cli", "figures"), default="simulate")
    p.add_argument("--child", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        return child(args.child, args.steps, args.path)
    print("| scenario | steps | path | estimate [MB] | measured peak [MB] | estimate / measured |")
    print("|---|---|---|---|---|---|")
    for name in args.scenarios:
        r = measure(name, args.steps, args.path)
        print(f"| {name} | {r['steps']:,} | {r['path']} | {r['estimate'] / 1e6:.0f} | "
              f"{r['measured'] / 1e6:.0f} | {r['ratio']:.2f} |", flush=True)


if __name__ == "__main__":
    sys.exit(main())
