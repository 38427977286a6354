"""Command-line front of sweeps and tuning: ``sweep``, ``sweep-report``, ``tune``."""

import sys

from ..errors import BsrtrackError

__all__ = ["register"]


def _positive(name, value):
    if value is not None and value < 1:
        raise BsrtrackError(f"{name} must be >= 1, got {value}")


def cmd_sweep(args):
    from .sweep import load_sweep_spec, run_sweep
    _positive("--workers", args.workers)
    _positive("--threads", args.threads)
    spec = load_sweep_spec(args.spec)
    try:
        out = run_sweep(spec, args.out, scheduler=args.scheduler, workers=args.workers,
                        resume=args.resume, threads=args.threads, report=not args.no_report,
                        progress=not args.no_progress)
    except KeyboardInterrupt:
        print(f"bsrtrack: interrupted; the chunks written are kept: run the same command with "
              f"--resume to finish {args.out}", file=sys.stderr)
        return 130
    print(f"wrote {out}")
    return 0


def cmd_sweep_report(args):
    from .sweep_report import sweep_report
    print(f"wrote {sweep_report(args.dir, metric=args.metric)}")
    return 0


def cmd_tune(args):
    from .tune import load_tune_config, tune
    _positive("--workers", args.workers)
    cfg = load_tune_config(args.spec)
    try:
        res = tune(cfg, args.out, scheduler=args.scheduler, workers=args.workers,
                   resume=args.resume, progress=not args.no_progress)
    except KeyboardInterrupt:
        print(f"bsrtrack: interrupted; the study is kept: run the same command with --resume "
              f"to finish {args.out}", file=sys.stderr)
        return 130
    print(res.describe())
    print(f"wrote {args.out}")
    return 0


def _cluster_args(s):
    s.add_argument("--scheduler", metavar="ADDRESS",
                   help="a running Dask scheduler, e.g. tcp://host:8786 (default: a local "
                        "cluster of one worker process per core)")
    s.add_argument("--workers", type=int, help="worker processes of the local cluster")
    s.add_argument("--resume", action="store_true",
                   help="continue the run already in --out (only what is missing runs)")
    s.add_argument("--no-progress", action="store_true", help="no progress bar")


def register(sub):
    """Add the ``sweep``, ``sweep-report`` and ``tune`` subcommands to ``sub``."""
    s = sub.add_parser("sweep", help="parameter sweep on Dask (resumable), with robustness maps")
    s.add_argument("spec", help="sweep spec TOML ([sweep] and [sweep.vary])")
    s.add_argument("--out", required=True, help="output folder (runs/*.parquet, summary.md)")
    _cluster_args(s)
    s.add_argument("--threads", type=int, default=1, help="numba threads per chunk (default 1)")
    s.add_argument("--no-report", action="store_true", help="skip summary.md and the figures")
    s.set_defaults(fn=cmd_sweep)

    s = sub.add_parser("sweep-report", help="summary.md and robustness maps of a sweep folder")
    s.add_argument("dir", help="the folder of a sweep")
    s.add_argument("--metric", help="metric of the maps (default: the spec's, or ed_ss)")
    s.set_defaults(fn=cmd_sweep_report)

    s = sub.add_parser("tune", help="tune controller gains with Optuna on Dask (resumable)")
    s.add_argument("spec", help="tuning spec TOML ([tune], [tune.params], [tune.cost])")
    s.add_argument("--out", required=True, help="output folder (study.db, best.toml, figures)")
    _cluster_args(s)
    s.set_defaults(fn=cmd_tune)
