"""``bsrtrack protocol``: its options and what each mode runs.

The protocol itself (paths, draws, cells, tables) is `bsrtrack.experiments.protocol`;
``--tune`` runs the equal-budget studies of `bsrtrack.experiments.equal_budget`.
"""

from pathlib import Path

from ..errors import ConfigError
from .protocol import DRAW_SEED, evaluate, merge, nmpc_ablation

__all__ = ["add_arguments", "run_from_args"]


def add_arguments(parser):
    """Options of ``bsrtrack protocol``."""
    parser.add_argument("--out", default="bsrtrack-results/protocol", help="output folder")
    parser.add_argument("--draws", type=int, default=1000,
                        help="draws per cell for the compiled controllers (default 1000)")
    parser.add_argument("--nmpc-draws", type=int, default=100,
                        help="NMPC draws on its target cells (30%% of them on held-out cells)")
    parser.add_argument("--no-nmpc", action="store_true", help="skip the NMPC (no CasADi)")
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
                             "paths (bsrtrack.experiments.equal_budget) and write tuned-*.toml to --out")
    parser.add_argument("--trials", type=int, default=48,
                        help="--tune: sampler trials per controller")
    parser.add_argument("--polish", type=int, default=24,
                        help="--tune: coordinate-search trials after them, per controller")
    parser.add_argument("--tune-draws", type=int, default=24,
                        help="--tune: runs per design path and trial")
    parser.add_argument("--controllers", nargs="+", metavar="NAME",
                        help="--tune: only these controllers (default: all)")
    parser.add_argument("--presets", metavar="DIR",
                        help="compare the tuned-<name>.toml presets in DIR (a --tune output) "
                             "instead of the shipped ones")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="run on this Dask scheduler: the compiled cells, or with --tune the "
                             "trials (default: this process; --tune: a local cluster)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes")
    parser.add_argument("--overwrite", action="store_true", help="replace earlier results in --out")


def run_from_args(args, progress=print, notice=None):
    """``bsrtrack protocol``: validate the options, run, return the exit status."""
    for name in ("draws", "workers"):
        if getattr(args, name) < 1:
            raise ConfigError(f"--{name} must be >= 1, got {getattr(args, name)}")
    if args.nmpc_draws < 0:
        raise ConfigError(f"--nmpc-draws must be >= 0, got {args.nmpc_draws}")
    if args.presets and not Path(args.presets).is_dir():
        raise ConfigError(f"--presets {args.presets}: no such folder (a bsrtrack protocol --tune "
                          "output)")
    if notice:
        notice()
    if args.tune:
        from .equal_budget import Budget, tune_all
        for name, least in (("trials", 1), ("tune_draws", 1), ("polish", 0)):
            if getattr(args, name) < least:
                raise ConfigError(f"--{name.replace('_', '-')} must be >= {least}, "
                                  f"got {getattr(args, name)}")
        budget = Budget(trials=args.trials, polish=args.polish, seeds=args.tune_draws,
                        heldout_seeds=args.tune_draws)
        tune_all(args.out, budget, args.controllers, args.scheduler, args.workers, progress=progress)
        return 0
    if args.merge:
        merge(args.out, args.merge, progress)
        return 0
    if args.nmpc_ablation:
        nmpc_ablation(args.out, max(args.nmpc_draws, 1), args.workers, progress, args.overwrite)
        return 0
    paths = ("held-out" if args.held_out_only else "design" if args.design_only else
             "missions" if args.missions_only else "all")
    evaluate(args.out, args.draws, args.nmpc_draws, not args.no_nmpc, paths, args.overwrite,
             progress, args.workers, compiled=not args.nmpc_only, presets=args.presets,
             scheduler=args.scheduler, draw_seed=args.seed)
    return 0
