"""``bsrtrack compare [SPEC]`` and ``bsrtrack protocol`` (the protocol spec's options).

``bsrtrack compare`` runs a spec (`bsrtrack.experiments.comparison.spec`):
a shipped one by name (``protocol``, the default, or ``grid``) or a TOML file.
``bsrtrack protocol`` is ``bsrtrack compare protocol`` with the options it
always had (``--draws``, ``--nmpc-draws``, ``--no-nmpc``, ``--held-out-only``,
``--missions-only``, ``--design-only``, ``--nmpc-only``, ``--merge``, ``--seed``,
``--presets``), and runs the two studies that go with it: ``--tune`` (the
equal-budget search, `bsrtrack.experiments.equal_budget`) and
``--nmpc-ablation`` (`bsrtrack.experiments.nmpc_ablation`).
"""

from pathlib import Path

from ...errors import ConfigError
from .definitions import DRAW_SEED

__all__ = ["add_compare_arguments", "add_protocol_arguments", "compare_from_args",
           "protocol_from_args"]


def _common(parser, tune=False):
    parser.add_argument("--presets", metavar="DIR",
                        help="take each preset controller from DIR/PRESET.toml where it exists "
                             "(a --tune output) instead of the shipped presets")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="run the compiled cells on this Dask scheduler" + (
                            ", or with --tune the trials (default: this process; --tune: a "
                            "local cluster)" if tune else " (default: this process)"))
    parser.add_argument("--workers", type=int, default=2,
                        help="worker processes (controllers that run in Python)")
    parser.add_argument("--overwrite", action="store_true", help="replace earlier results in --out")


def add_compare_arguments(parser):
    """Options of ``bsrtrack compare``."""
    parser.add_argument("spec", nargs="?", default="protocol",
                        help="a shipped spec (protocol, the default; grid) or a spec TOML file")
    parser.add_argument("--out", help="output folder (default bsrtrack-results/compare/<UTC time>/)")
    parser.add_argument("--draws", type=int, help="draws per cell (default: the spec's)")
    parser.add_argument("--seeds", type=int, dest="seeds", help="the same as --draws")
    parser.add_argument("--seed", type=int, help="seed of the draws (default: the spec's)")
    parser.add_argument("--controllers", nargs="+", metavar="NAME",
                        help="only these controllers of the spec")
    parser.add_argument("--sets", nargs="+", metavar="SET",
                        help="only the paths of these sets (design, held-out, missions)")
    parser.add_argument("--paths", nargs="+", metavar="NAME", help="only these paths of the spec")
    parser.add_argument("--merge", metavar="DIR",
                        help="instead: add the cells of the comparison in DIR to the one in --out")
    parser.add_argument("--format", choices=("png", "pdf", "svg"), default="png",
                        help="trace plot format (default png)")
    parser.add_argument("--dpi", type=float, help="trace plot resolution (default 120)")
    _common(parser)


def add_protocol_arguments(parser):
    """Options of ``bsrtrack protocol`` (the ``protocol`` spec)."""
    parser.add_argument("--out", default="bsrtrack-results/protocol", help="output folder")
    parser.add_argument("--draws", type=int, default=1000,
                        help="draws per cell for the compiled controllers (default 1000)")
    parser.add_argument("--nmpc-draws", type=int, default=100,
                        help="NMPC draws per cell (a CasADi NMPC: on its cells of the spec)")
    parser.add_argument("--no-nmpc", action="store_true", help="skip the NMPC")
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--held-out-only", action="store_true",
                       help="only the held-out paths and missions")
    group.add_argument("--missions-only", action="store_true", help="only the held-out missions")
    group.add_argument("--design-only", action="store_true", help="only the design paths")
    parser.add_argument("--nmpc-ablation", action="store_true",
                        help="instead: the NMPC ingredients' ablation (--nmpc-draws per path)")
    parser.add_argument("--nmpc-only", action="store_true",
                        help="only the NMPC cells (to --merge into a run of the others)")
    parser.add_argument("--merge", metavar="DIR",
                        help="instead: add the cells of the run in DIR to the run in --out")
    parser.add_argument("--seed", type=int, default=DRAW_SEED,
                        help=f"seed of the draws (default {DRAW_SEED}; others re-check a result "
                             "on draws nobody looked at)")
    parser.add_argument("--tune", action="store_true",
                        help="instead: tune every controller with one budget on the design "
                             "paths (bsrtrack.experiments.equal_budget) and write tuned-*.toml "
                             "to --out")
    parser.add_argument("--trials", type=int, default=48,
                        help="--tune: sampler trials per controller")
    parser.add_argument("--polish", type=int, default=24,
                        help="--tune: coordinate-search trials after them, per controller")
    parser.add_argument("--tune-draws", type=int, default=24,
                        help="--tune: runs per design path and trial")
    parser.add_argument("--controllers", nargs="+", metavar="NAME",
                        help="--tune: only these controllers (default: all)")
    _common(parser, tune=True)


def _check(args):
    if args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    if args.presets and not Path(args.presets).is_dir():
        raise ConfigError(f"--presets {args.presets}: no such folder (a bsrtrack protocol --tune "
                          "output)")


def _draws(value, option):
    if value is not None and value < 1:
        raise ConfigError(f"{option} must be >= 1, got {value}")
    return value


def _run(spec, args, progress, notice, out):
    from .runner import run_comparison
    if args.presets:
        spec = spec.with_presets(args.presets)
    if notice:
        notice()
    run_comparison(spec, out, args.overwrite, progress, args.workers, args.scheduler,
                   fmt=getattr(args, "format", "png"), dpi=getattr(args, "dpi", None))
    return 0


def compare_from_args(args, progress=print, notice=None):
    """``bsrtrack compare``: read the spec, apply the options, run; the exit status."""
    from .runner import merge
    from .spec import load_spec
    _check(args)
    if args.merge:
        if not args.out:
            raise ConfigError("--merge needs --out (the comparison to add the cells to)")
        merge(args.out, args.merge, progress)
        return 0
    if args.draws is not None and args.seeds is not None and args.draws != args.seeds:
        raise ConfigError(f"--draws {args.draws} and --seeds {args.seeds} disagree (--seeds is "
                          "the same as --draws)")
    n = _draws(args.draws if args.draws is not None else args.seeds,
               "--draws" if args.draws is not None else "--seeds")
    spec = load_spec(args.spec).with_draws(n, args.seed)
    spec = spec.select(args.controllers, args.paths, args.sets)
    return _run(spec, args, progress, notice, args.out)


def protocol_from_args(args, progress=print, notice=None):
    """``bsrtrack protocol``: the protocol spec with the options it always had, or
    ``--tune``, ``--nmpc-ablation`` or ``--merge``; the exit status."""
    from .runner import merge
    from .spec import load_spec
    _check(args)
    _draws(args.draws, "--draws")
    if args.nmpc_draws < 0:
        raise ConfigError(f"--nmpc-draws must be >= 0, got {args.nmpc_draws}")
    if args.tune:
        if notice:
            notice()
        from ..equal_budget import Budget, tune_all
        for name, least in (("trials", 1), ("tune_draws", 1), ("polish", 0)):
            if getattr(args, name) < least:
                raise ConfigError(f"--{name.replace('_', '-')} must be >= {least}, "
                                  f"got {getattr(args, name)}")
        budget = Budget(trials=args.trials, polish=args.polish, seeds=args.tune_draws,
                        heldout_seeds=args.tune_draws)
        tune_all(args.out, budget, args.controllers, args.scheduler, args.workers,
                 progress=progress)
        return 0
    if args.merge:
        merge(args.out, args.merge, progress)
        return 0
    if args.nmpc_ablation:
        if notice:
            notice()
        from ..nmpc_ablation import nmpc_ablation
        nmpc_ablation(args.out, n=max(args.nmpc_draws, 1), workers=args.workers,
                      progress=progress, overwrite=args.overwrite)
        return 0
    spec = load_spec("protocol")
    nmpc = 0 if args.no_nmpc else min(args.nmpc_draws, args.draws)
    spec = spec.with_draws(args.draws, args.seed, {"nmpc": nmpc})
    sets = (("held-out", "missions") if args.held_out_only else ("design",) if args.design_only
            else ("missions",) if args.missions_only else None)
    ctrls = ["nmpc"] if args.nmpc_only else None
    if ctrls and "nmpc" not in spec.controllers:
        raise ConfigError("--nmpc-only with --no-nmpc or --nmpc-draws 0 runs nothing")
    spec = spec.select(ctrls, None, sets)
    return _run(spec, args, progress, notice, args.out)
