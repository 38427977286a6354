"""Command line: ``bsrtrack list | run | reproduce | compare | adrc-plus | animate``.

Exit status: 0 when the run tracks, 3 when it finished but lost the path, 1
when it diverged or failed (`EXIT_STATUS`), 2 for a user error (unknown
scenario, malformed file, bad value, existing results), which prints one
line and no traceback.
"""

import argparse
import io
import sys
import time

from .errors import BsrtrackError

EXIT_USAGE = 2
#: Exit status of ``bsrtrack run`` by the run's status.
EXIT_STATUS = {"tracking": 0, "lost": 3, "diverged": 1, "failed": 1}


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise BsrtrackError(f"{message} (see `{self.prog} --help`)")


def _progress(text):
    print(text, flush=True)


def _compile_notice():
    # The first run in a fresh install compiles the kernels (cached after).
    print("preparing compiled kernels (first run after install: ~10-20 s)...",
          file=sys.stderr, flush=True)


def cmd_list(args):
    from .scenario import list_scenarios, load_scenario
    for name in list_scenarios():
        print(f"{name:28s} {load_scenario(name).description}")
    return 0


def cmd_run(args):
    import numpy as np

    from .io import atomic_write_json, atomic_write_text, prepare_out_dir
    from .scenario import load_scenario
    from .simulation import simulate

    scenario = load_scenario(args.scenario, args.set)
    out = prepare_out_dir(args.out or f"bsrtrack-results/{scenario.name}", args.overwrite,
                          "summary.json")
    _compile_notice()
    t0 = time.perf_counter()
    res = simulate(scenario, seed=args.seed,
                   progress=None if scenario.controller.compiled else _progress)
    _progress(f"{scenario.name}: {res.message} in {time.perf_counter() - t0:.2f} s")
    buf = io.StringIO()
    np.savetxt(buf, res.trace, delimiter=",", header=",".join(res.names), comments="",
               fmt="%.9g")
    atomic_write_text(out / "trace.csv", buf.getvalue())
    atomic_write_json(out / "scenario.json", scenario.to_dict())
    if not args.no_figures:
        from .plots import save_figures
        save_figures(res, out)
    atomic_write_json(out / "summary.json", {"scenarios": {scenario.name: res.summary()},
                                             "metrics": res.metrics, "status": res.status,
                                             "success": res.success, "message": res.message})
    for k, v in res.summary().items():
        print(f"  {k:20s} {v}")
    print(f"wrote {out}")
    return EXIT_STATUS[res.status]


def cmd_reproduce(args):
    from .experiments.reproduce import reproduce
    _compile_notice()
    reproduce(args.out, overwrite=args.overwrite, figures=not args.no_figures,
              progress=_progress)
    return 0


def cmd_compare(args):
    from .experiments.compare import load_compare_config, run_compare
    cfg = load_compare_config(args.config)
    if args.seeds is not None:
        if args.seeds < 1:
            raise BsrtrackError(f"--seeds must be >= 1, got {args.seeds}")
        import dataclasses
        cfg = dataclasses.replace(cfg, seeds=args.seeds)
    _compile_notice()
    run_compare(cfg, args.out, overwrite=args.overwrite, progress=_progress)
    return 0


def cmd_adrc_plus(args):
    from .experiments.adrc_plus import evaluate
    if args.seeds < 2:
        raise BsrtrackError(f"--seeds must be >= 2, got {args.seeds}")
    _compile_notice()
    evaluate(args.out, seeds=args.seeds, nmpc=not args.no_nmpc, overwrite=args.overwrite,
             progress=_progress)
    return 0


def cmd_protocol(args):
    from .experiments.protocol import run_from_args
    return run_from_args(args, _progress, _compile_notice)


def cmd_animate(args):
    from .animate import animate
    from .scenario import load_scenario
    scenario = load_scenario(args.scenario, args.set)
    _compile_notice()
    path = animate(scenario, args.out, fps=args.fps, speed=args.speed, overwrite=args.overwrite,
                   seed=args.seed, progress=_progress)
    print(f"wrote {path}")
    return 0


def build_parser():
    p = _Parser(prog="bsrtrack", description="ADRC trajectory tracking for a biomimetic "
                                             "spherical underwater robot.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    s = sub.add_parser("list", help="list the shipped scenarios")
    s.set_defaults(fn=cmd_list)

    s = sub.add_parser("run", help="simulate one scenario (name or .toml path)")
    s.add_argument("scenario", help="scenario name (see `bsrtrack list`) or TOML file")
    s.add_argument("--out", help="output folder (default bsrtrack-results/NAME)")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value, e.g. controller.yaw.kp=0.09 (repeatable)")
    s.add_argument("--seed", type=int, help="disturbance seed (overrides simulation.seed)")
    s.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    s.add_argument("--overwrite", action="store_true", help="replace earlier results in --out")
    s.set_defaults(fn=cmd_run)

    s = sub.add_parser("reproduce", help="run the paper's simulations and write the report")
    s.add_argument("--out", default="bsrtrack-results/reproduce", help="output folder")
    s.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    s.add_argument("--overwrite", action="store_true", help="replace earlier results in --out")
    s.set_defaults(fn=cmd_reproduce)

    s = sub.add_parser("compare", help="compare controllers x trajectories x conditions x seeds")
    s.add_argument("config", nargs="?", help="comparison TOML (default: the shipped one)")
    s.add_argument("--out", default="bsrtrack-results/compare", help="output folder")
    s.add_argument("--seeds", type=int, help="override the number of seeds")
    s.add_argument("--overwrite", action="store_true", help="replace earlier results in --out")
    s.set_defaults(fn=cmd_compare)

    s = sub.add_parser("adrc-plus", help="evaluate ADRC+: ablation, mismatch vs NMPC, compute")
    s.add_argument("--out", default="bsrtrack-results/adrc-plus", help="output folder")
    s.add_argument("--seeds", type=int, default=20, help="seeds per cell")
    s.add_argument("--no-nmpc", action="store_true", help="skip the NMPC runs (no CasADi)")
    s.add_argument("--overwrite", action="store_true", help="replace earlier results in --out")
    s.set_defaults(fn=cmd_adrc_plus)

    s = sub.add_parser("protocol", help="distributions over random draws, design and held-out paths")
    from .experiments.protocol import add_arguments
    add_arguments(s)
    s.set_defaults(fn=cmd_protocol)

    s = sub.add_parser("animate", help="GIF of the robot, its heading and its thrusts")
    s.add_argument("scenario", help="scenario name or TOML file")
    s.add_argument("--out", help="GIF path (default bsrtrack-results/NAME.gif)")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value (repeatable)")
    s.add_argument("--seed", type=int, help="disturbance seed")
    s.add_argument("--fps", type=float, default=10.0, help="frames per second of the GIF")
    s.add_argument("--speed", type=float, default=10.0, help="simulated seconds per GIF second")
    s.add_argument("--overwrite", action="store_true", help="replace an existing GIF")
    s.set_defaults(fn=cmd_animate)
    return p


def main(argv=None):
    """Entry point; returns the exit status."""
    try:
        args = build_parser().parse_args(argv)
        return args.fn(args)
    except BsrtrackError as exc:
        print(f"bsrtrack: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("bsrtrack: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
