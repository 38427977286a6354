"""Subcommands ``excite`` and ``identify`` (registered by ``bsrtrack.cli``)."""

import math

from ..errors import BsrtrackError

__all__ = ["register"]


def _print(text):
    print(text, flush=True)


def cmd_excite(args):
    from ..scenario import load_scenario
    from .excite import Plan, write_plan
    scenario = load_scenario(args.scenario, args.set)
    plan = Plan(box=tuple(args.box), duration=args.duration, omega=args.omega,
                margin=args.margin)
    write_plan(scenario, args.out, plan, segment=args.segment, seed=args.seed, progress=_print,
               overwrite=args.overwrite)
    _print(f"wrote {args.out} and {args.out[:-5]}.csv: fly it with `bsrtrack serve {args.out}`")
    return 0


def cmd_identify(args):
    from ..io import results_dir
    from ..scenario import load_scenario
    from .identify import identify, write_outputs
    if args.latency is not None and not 0 <= args.latency <= 15:
        raise BsrtrackError(f"--latency must be 0 to 15 samples, got {args.latency}")
    if args.bootstrap < 0:
        raise BsrtrackError(f"--bootstrap must be >= 0 resamples, got {args.bootstrap}")
    if not (math.isfinite(args.segment) and args.segment > 0):
        raise BsrtrackError(f"--segment must be > 0 s, got {args.segment}")
    scenario = load_scenario(args.scenario or "tuned-adrc-plus", args.set)
    with results_dir(args.out, label="identify", overwrite=args.overwrite) as staging:
        result = identify(args.logs, scenario, scenario_given=args.scenario is not None,
                          segment=args.segment, latency=args.latency, holdout=args.holdout,
                          bootstrap=args.bootstrap, fit_current=args.current, seed=args.seed,
                          figures=not args.no_figures, method=args.method, progress=_print)
        write_outputs(staging, result, scenario)
    for name, e in result["estimates"].items():
        _print(f"  {name:4s} {e['value']:10.5g} +- {e['se']:.3g}  (95%: {e['ci95'][0]:.5g} .. "
               f"{e['ci95'][1]:.5g})")
    if "validation" in result:
        v = result["validation"]
        _print(f"  held-out RMS: {1000 * v['rms_xy']:.2f} mm, {1000 * v['rms_psi']:.2f} mrad "
               f"(prior plant {1000 * v['prior_rms_xy']:.2f} mm, "
               f"{1000 * v['prior_rms_psi']:.2f} mrad)")
    from ..io import DEFAULT_ROOT
    _print(f"wrote {args.out or DEFAULT_ROOT + '/identify/latest'} ({result['seconds']:.1f} s)")
    return 0


def register(sub):
    """Add ``excite`` and ``identify`` to the ``bsrtrack`` subparsers ``sub``."""
    s = sub.add_parser("excite", help="an excitation path for identification, with predicted "
                                      "standard errors")
    s.add_argument("scenario", help="scenario (name or TOML): robot, camera, controller")
    s.add_argument("--out", required=True, help="plan to write (PLAN.toml; PLAN.csv beside it)")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value (repeatable)")
    s.add_argument("--box", type=float, nargs=4, default=[-2.0, 2.0, -2.0, 2.0],
                   metavar=("XMIN", "XMAX", "YMIN", "YMAX"), help="workspace [m]")
    s.add_argument("--margin", type=float, default=0.3, help="distance kept from the walls [m]")
    s.add_argument("--duration", type=float, default=300.0, help="length of the plan [s]")
    s.add_argument("--omega", type=float, default=0.04, help="mean rate of the figure eight "
                                                             "[rad/s]")
    s.add_argument("--segment", type=float, default=10.0, help="shooting segment [s]")
    s.add_argument("--seed", type=int, default=0, help="seed of the predicting flight")
    s.add_argument("--overwrite", action="store_true", help="replace an existing plan")
    s.set_defaults(fn=cmd_excite)

    s = sub.add_parser("identify", help="the plant (eq. 1-4) from serve/sitl MCAP or CSV logs")
    s.add_argument("logs", nargs="+", help="logs: .mcap (serve or sitl) or .csv "
                                           "(t,x,y,psi,f1,f2,f3,f4)")
    s.add_argument("--out", help="output folder (default bsrtrack-results/identify/<UTC time>/)")
    s.add_argument("--scenario", help="prior plant, thrusters and base of scenario.toml "
                                      "(default tuned-adrc-plus; thrusters from an MCAP log)")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a --scenario value (repeatable)")
    s.add_argument("--segment", type=float, default=10.0, help="shooting segment [s]")
    s.add_argument("--latency", type=int, help="camera latency [samples] (default: identified)")
    s.add_argument("--holdout", type=int, default=5, help="hold out every N-th segment for "
                                                          "validation (0: none)")
    s.add_argument("--bootstrap", type=int, default=0, help="block-bootstrap resamples")
    s.add_argument("--method", choices=("pem", "oe"), default="pem",
                   help="pem: prediction error with the noise model, started from the output "
                        "error fit (default); oe: the output-error fit alone")
    s.add_argument("--current", action="store_true", help="also fit a constant current "
                                                          "(--method oe)")
    s.add_argument("--seed", type=int, default=0, help="bootstrap seed")
    s.add_argument("--no-figures", action="store_true", help="skip fit.png and residuals.png")
    s.add_argument("--overwrite", action="store_true", help="replace the results in --out")
    s.set_defaults(fn=cmd_identify)
