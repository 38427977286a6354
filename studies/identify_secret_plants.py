"""Identification of 20 secret plants (every parameter of Table I times U[0.5, 1.5]).

    python studies/identify_secret_plants.py [--plants 20] [--out results/ident-bench]

300 s of the ``bsrtrack excite`` plan flown closed loop by the tuned ADRC+
on each plant in ``simulate``, camera noise 3 mm / 5 mrad two samples late
and Table I random forces; each log identified with the latency found by
the fit.  Prints per parameter the median and worst relative error, the
plants within 5% and 10%, and the coverage of the 95% intervals; writes
``rows.json`` and ``summary.json``.
"""

import argparse
import json
import sys
import tempfile
from pathlib import Path


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--plants", type=int, default=20)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--duration", type=float, default=300.0)
    ap.add_argument("--out", default="results/ident-bench")
    args = ap.parse_args(argv)
    from bsrtrack.ident.evaluate import evaluate, secret_plants, summarize
    from bsrtrack.ident.excite import Plan, design_path, plan_scenario, write_csv
    from bsrtrack.scenario import load_scenario
    base = load_scenario("tuned-adrc-plus")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        plan = Plan(duration=args.duration)
        write_csv(Path(tmp) / "plan.csv", design_path(plan))
        sc = plan_scenario(base, Path(tmp) / "plan.csv", plan)
        plants = secret_plants(base.plant.as_array(), args.plants, args.seed)
        rows = evaluate(sc, plants, tmp, base, seed=args.seed, progress=print)
    summary = summarize(rows)
    (out / "rows.json").write_text(json.dumps(rows, indent=1))
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    for name, s in summary["per_parameter"].items():
        print(f"{name}: median |error| {100 * s['median_abs_error']:.2f}%, worst "
              f"{100 * s['max_abs_error']:.2f}%, within 5% {s['within_5pct']}/{summary['plants']}"
              f", within 10% {s['within_10pct']}/{summary['plants']}, 95% coverage "
              f"{100 * s['coverage']:.0f}%")
    print(f"coverage of all intervals {100 * summary['coverage']:.1f}%; identify wall time "
          f"median {summary['seconds']['median']:.1f} s, max {summary['seconds']['max']:.1f} s; "
          f"CPU median {summary['cpu_seconds']['median']:.1f} s, max "
          f"{summary['cpu_seconds']['max']:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
