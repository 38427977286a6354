"""The benchmark suite's one entry point.

    python bench                      # list the benchmarks and what each feeds
    python bench NAME [ARGS ...]      # run one, with its own options (NAME --help)
    python bench all                  # every one, as recorded in BENCHMARKS.md

Every script here feeds a section of BENCHMARKS.md (or docs/soak.md) and
measures against a baseline run side by side in the same process; studies
of one controller's behaviour live in ``studies/`` instead.  The scripts
import the independent plain-Python implementation ``baseline.py`` from
this folder, which Python puts first on the path when it runs a script or
this folder.
"""

import runpy
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent

#: name -> (what it measures, the arguments that write its section, approximate time)
SUITE = {
    "run": ("one run against plain Python and python-control; batch throughput; memory; "
            "start-up; controller step (BENCHMARKS.md, first sections)",
            ["--out", "BENCHMARKS.md"], "2-3 min"),
    "loop_speed": ("the closed loop before and after a revision, interleaved "
                   "(BENCHMARKS.md, closed-loop speed)",
                   ["--before", "8fcb6ff", "--repeat", "3", "--runs", "500"], "5 min"),
    "sweep": ("a Dask sweep against one in-process batch (BENCHMARKS.md, Sweeps on Dask)",
              ["--out", "BENCHMARKS.md"], "11 min"),
    "gym_vector": ("Gymnasium robot-steps per second, vector against SyncVectorEnv "
                   "(BENCHMARKS.md, Gymnasium environments)", ["--out", "BENCHMARKS.md"], "5 s"),
    "sb3_vec": ("Stable-Baselines3: TrackSB3VecEnv against DummyVecEnv, robot-steps/s "
                "(docs/rl.md)", [], "30 s"),
    "nmpc_speed": ("the compiled NMPC against CasADi/IPOPT per solve "
                   "(BENCHMARKS.md, Compiled NMPC)", [], "20 s"),
    "nmpc_agreement": ("the compiled NMPC against IPOPT, cell by cell "
                       "(BENCHMARKS.md, Compiled NMPC)", [], "1 min"),
    "recovery": ("serve against sitl: the error after a blackout and a heartbeat gap, resume "
                 "against hold (docs/deploy.md)", [], "3 min"),
    "memory": ("peak memory of 1e6-period runs against the memory check's estimate "
               "(BENCHMARKS.md, Memory of long runs)", ["--steps", "1000000"], "2 min"),
    "serve_memory": ("serve's resident set over hours of 50 Hz periods on a simulated clock "
                     "(BENCHMARKS.md, serve's memory)", ["--hours", "4", "--samples", "49",
                                                         "--warmup", "0.5"], "25-60 min"),
    "loaded": ("serve against sitl for 90 s with a busy loop on every core, against offline "
               "(BENCHMARKS.md, serve on a loaded machine)", [], "2 min"),
    "soak": ("serve against sitl in real time with faults (docs/soak.md)",
             ["--duration", "600", "--time-scale", "1", "--figure", "docs/figures/soak.png",
              "--markdown", "docs/soak.md"], "10 min"),
}


def _run(name, argv):
    script = HERE / f"{name}.py"
    old = sys.argv
    sys.argv = [str(script), *argv]
    try:
        runpy.run_path(str(script), run_name="__main__")
    except SystemExit as exc:  # a script's own exit status
        if exc.code not in (None, 0):
            raise
    finally:
        sys.argv = old


def main(argv):
    if not argv or argv[0] in ("-h", "--help", "list"):
        print(__doc__.strip().splitlines()[0])
        for name, (what, args, took) in SUITE.items():
            print(f"  {name:15s} {what}\n  {'':15s} python bench {name} {' '.join(args)}  "
                  f"(~{took})")
        return 0
    name, rest = argv[0], argv[1:]
    if name == "all":
        for n, (_, args, _) in SUITE.items():
            t0 = time.perf_counter()
            print(f"== python bench {n} {' '.join(args)}", flush=True)
            _run(n, args)
            print(f"== {n}: {time.perf_counter() - t0:.0f} s", flush=True)
        return 0
    if name not in SUITE:
        print(f"bench: unknown benchmark {name!r}; one of: {', '.join(SUITE)}, all",
              file=sys.stderr)
        return 2
    _run(name, rest)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
