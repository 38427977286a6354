"""Command line: ``bsrtrack list | run | reproduce | compare | adrc-plus | animate | sweep |
sweep-report | tune | analyze | serve | sitl | log-report | replay | keygen | warm-up |
excite | identify``.

Exit status: 0 when the run tracks, 3 when it finished but lost the path, 1
when it diverged or failed (`bsrtrack.status.RunStatus.exit_code`), 2 for a user error (unknown
scenario, malformed file, bad value, existing results), which prints one
line and no traceback.
"""

import argparse
import signal
import sys
import time

from .errors import BsrtrackError
from .status import EXIT_USAGE, exit_code

FORMATS = ("png", "pdf", "svg")  # bsrtrack.plots.FORMATS, without importing matplotlib


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise BsrtrackError(f"{message} (see `{self.prog} --help`)")


def _progress(text):
    print(text, flush=True)


def _compile_notice():
    from ._progress import compile_notice
    compile_notice()


def _figure_options(s):
    s.add_argument("--no-figures", action="store_true", help="skip the figures")
    s.add_argument("--format", choices=FORMATS, default="png", help="figure format (default png)")
    s.add_argument("--dpi", type=float, help="figure resolution (default 150)")
    s.add_argument("--unwrap-heading", action="store_true",
                   help="draw the heading continuous instead of wrapped to (-pi, pi]")


def _check_dpi(args):
    import math
    if args.dpi is not None and not (math.isfinite(args.dpi) and 10 <= args.dpi <= 2400):
        raise BsrtrackError(f"--dpi must be between 10 and 2400, got {args.dpi}")


def cmd_list(args):
    from .scenario import list_scenarios, load_scenario
    for name in list_scenarios():
        print(f"{name:28s} {load_scenario(name).description}")
    return 0


def cmd_run(args):
    from .io import results_dir
    from .results import TRACE_ROW_GROUP, write_run
    from .scenario import load_scenario
    from .simulation import check_memory, simulate

    _check_dpi(args)
    if args.foxglove is not None:
        from .deploy.foxglove import parse_address
        parse_address(args.foxglove)  # a bad address before the run, not after
    scenario = load_scenario(args.scenario, args.set)
    if args.seed is not None:  # recorded in scenario.toml: the folder re-runs as it ran
        scenario = load_scenario(args.scenario, [*args.set, f"simulation.seed={args.seed}"])
    check_memory(scenario, 1, write_rows=TRACE_ROW_GROUP)  # before anything is written
    with results_dir(args.out, label=scenario.name, overwrite=args.overwrite) as staging:
        _compile_notice()
        t0 = time.perf_counter()
        res = simulate(scenario, progress=True)
        _progress(f"{scenario.name}: {res.message} in {time.perf_counter() - t0:.2f} s")
        summary = write_run(staging, res, seed=scenario.simulation.seed,
                            figures=not args.no_figures, fmt=args.format, dpi=args.dpi,
                            csv=args.csv, unwrap_heading=args.unwrap_heading)
        if args.mcap:  # the run as an MCAP log with Foxglove's channels (bsrtrack[deploy])
            from .deploy.mcaplog import write_run_log
            write_run_log(staging / "run.mcap", res)
    for k, v in res.summary().items():
        print(f"  {k:20s} {v}")
    print(f"wrote {_written(args.out, scenario.name)}")
    if args.foxglove is not None:
        from .deploy.mcaplog import write_run_log
        _progress(f"publishing the run on Foxglove WebSocket {args.foxglove} "
                  f"({scenario.simulation.duration:g} s; Ctrl-C stops)")
        write_run_log(None, res, live=args.foxglove)
    return exit_code(summary["status"])


def _written(out, label):
    """The folder a command just wrote (its `latest` link for default folders)."""
    from .io import DEFAULT_ROOT, folder_label
    return out if out is not None else f"{DEFAULT_ROOT}/{folder_label(label)}/latest"


def cmd_reproduce(args):
    from .experiments.reproduce import reproduce
    _check_dpi(args)
    reproduce(args.out, overwrite=args.overwrite, figures=not args.no_figures,
              progress=True, fmt=args.format, dpi=args.dpi,
              unwrap_heading=args.unwrap_heading)
    print(f"wrote {_written(args.out, 'reproduce')}")
    return 0


def cmd_compare(args):
    from .experiments.comparison.cli import compare_from_args
    _check_dpi(args)
    code = compare_from_args(args, _progress, _compile_notice)
    if not args.merge:
        print(f"wrote {_written(args.out, 'compare')}")
    return code


def cmd_adrc_plus(args):
    from .experiments.adrc_plus import evaluate
    if args.seeds < 2:
        raise BsrtrackError(f"--seeds must be >= 2, got {args.seeds}")
    evaluate(args.out, seeds=args.seeds, nmpc=not args.no_nmpc, overwrite=args.overwrite,
             progress=True)
    print(f"wrote {_written(args.out, 'adrc-plus')}")
    return 0


def cmd_protocol(args):
    from .experiments.comparison.cli import protocol_from_args
    code = protocol_from_args(args, _progress, _compile_notice)
    if not (args.merge or args.tune):
        print(f"wrote {_written(args.out, 'protocol')}")
    return code


def cmd_animate(args):
    from .animate import animate
    from .scenario import load_scenario
    scenario = load_scenario(args.scenario, args.set)
    path = animate(scenario, args.out, fps=args.fps, speed=args.speed, overwrite=args.overwrite,
                   seed=args.seed, progress=True)
    print(f"wrote {path}")
    return 0


def cmd_analyze(args):
    import importlib.util
    if importlib.util.find_spec("control") is None:
        raise BsrtrackError('analyze needs python-control: pip install "bsrtrack[control]"')
    from .interop.analyze import analyze
    from .scenario import load_scenario
    scenario = load_scenario(args.scenario, args.set)
    if args.delay is not None and args.delay < 0:
        raise BsrtrackError(f"--delay must be >= 0 periods, got {args.delay}")
    analyze(scenario, args.out, overwrite=args.overwrite, delay=args.delay,
            figures=not args.no_figures, progress=_progress)
    print(f"wrote {_written(args.out, 'analyze-' + scenario.name)}")
    return 0


def build_parser():
    p = _Parser(prog="bsrtrack", description="ADRC trajectory tracking for a biomimetic "
                                             "spherical underwater robot.")
    from ._version import __version__
    p.add_argument("--version", action="version", version=f"bsrtrack {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    s = sub.add_parser("list", help="list the shipped scenarios")
    s.set_defaults(fn=cmd_list)

    s = sub.add_parser("run", help="simulate one scenario (name or .toml path)")
    s.add_argument("scenario", help="scenario name (see `bsrtrack list`) or TOML file")
    s.add_argument("--out", help="output folder (default bsrtrack-results/NAME/<UTC time>/)")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value, e.g. controller.yaw.kp=0.09 (repeatable)")
    s.add_argument("--seed", type=int, help="disturbance seed (overrides simulation.seed)")
    _figure_options(s)
    s.add_argument("--csv", action="store_true", help="also write trace.csv")
    s.add_argument("--mcap", action="store_true",
                   help="also write run.mcap (MCAP log with Foxglove channels)")
    s.add_argument("--foxglove", metavar="[HOST:]PORT",
                   help="then publish the run to Foxglove live, at the simulated pace")
    s.add_argument("--overwrite", action="store_true", help="replace the results in --out")
    s.set_defaults(fn=cmd_run)

    s = sub.add_parser("reproduce", help="run the paper's simulations and write the report")
    s.add_argument("--out", help="output folder (default bsrtrack-results/reproduce/<UTC time>/)")
    _figure_options(s)
    s.add_argument("--overwrite", action="store_true", help="replace the results in --out")
    s.set_defaults(fn=cmd_reproduce)

    s = sub.add_parser("compare", help="compare controllers on paths and conditions over "
                                       "random draws (a spec: protocol, grid or a TOML file)")
    from .experiments.comparison.cli import add_compare_arguments, add_protocol_arguments
    add_compare_arguments(s)
    s.set_defaults(fn=cmd_compare)

    s = sub.add_parser("adrc-plus", help="evaluate ADRC+: ablation, mismatch vs NMPC, compute")
    s.add_argument("--out", help="output folder (default bsrtrack-results/adrc-plus/<UTC time>/)")
    s.add_argument("--seeds", type=int, default=20, help="seeds per cell")
    s.add_argument("--no-nmpc", action="store_true", help="skip the NMPC runs (no CasADi)")
    s.add_argument("--overwrite", action="store_true", help="replace earlier results in --out")
    s.set_defaults(fn=cmd_adrc_plus)

    s = sub.add_parser("protocol", help="bsrtrack compare protocol, with the protocol's options "
                                        "(and --tune, --nmpc-ablation)")
    add_protocol_arguments(s)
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

    from .experiments.sweep_cli import register
    register(sub)  # sweep, sweep-report, tune
    s = sub.add_parser("analyze", help="gain, phase and delay margins of the ADRC loops")
    s.add_argument("scenario", help="scenario name or TOML file (an adrc or adrc-plus controller)")
    s.add_argument("--out", help="output folder (default bsrtrack-results/analyze-NAME/<time>)")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value (repeatable)")
    s.add_argument("--delay", type=int, help="measurement delay [control periods] "
                                             "(default: the camera latency)")
    s.add_argument("--no-figures", action="store_true", help="skip the Bode and Nyquist PNGs")
    s.add_argument("--overwrite", action="store_true", help="replace earlier results in --out")
    s.set_defaults(fn=cmd_analyze)
    from .deploy.cli import add_commands  # serve, sitl, log-report, replay, keygen, warm-up
    add_commands(sub)
    from .ident.cli import register as add_ident  # excite, identify
    add_ident(sub)
    return p


def _terminate(signum, frame):
    # SIGTERM unwinds like Ctrl-C: staging folders are removed, workers stopped.
    from . import io
    io.signal_received = signum
    raise SystemExit(128 + signum)


def _interrupt(signum, frame):
    from . import io
    io.signal_received = signum
    raise KeyboardInterrupt


class _PipeSafe:
    """stdout that stops writing, quietly, once its reader has gone (``| head -1``).

    The command runs on and exits with its own status (3 for a lost run), instead of
    a ``BrokenPipeError`` traceback and exit 1.
    """

    def __init__(self, stream):
        self._stream = stream
        self._gone = False

    def _gone_now(self):
        self._gone = True
        import os
        try:  # what is still buffered, and the interpreter's last flush, go nowhere
            os.dup2(os.open(os.devnull, os.O_WRONLY), self._stream.fileno())
        except (OSError, ValueError):
            pass

    def write(self, text):
        if not self._gone:
            try:
                return self._stream.write(text)
            except BrokenPipeError:
                self._gone_now()
        return len(text)

    def flush(self):
        if not self._gone:
            try:
                self._stream.flush()
            except BrokenPipeError:
                self._gone_now()

    def __getattr__(self, name):
        return getattr(self._stream, name)


def main(argv=None):
    """Entry point; returns the exit status."""
    if argv is None and signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _terminate)
    if argv is None and signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, _interrupt)
    from . import io
    io.command_line = ["bsrtrack", *(sys.argv[1:] if argv is None else argv)]
    if argv is None:
        sys.stdout = _PipeSafe(sys.stdout)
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
