"""ADRC+ tuned on the identified plant against ADRC+ tuned on the true one, on secret plants.

    python studies/identify_then_tune.py [--plants 20] [--first 0] [--trials 16]
        [--polish 8] [--seeds 8] [--eval-seeds 32] [--out results/ident-tune]

For each secret plant (every parameter of Table I times U[0.5, 1.5], the
draws of ``studies/identify_secret_plants.py``): 300 s of the ``bsrtrack
excite`` plan of ``tuned-adrc-plus`` flown in ``simulate`` on it (camera
3 mm / 5 mrad two samples late, Table I random forces), identified by
``bsrtrack identify`` (latency found by the fit); then two ``bsrtrack tune``
studies with the same budget, sampler seed and training seeds:

- *identified*: the spec ``identify`` writes (``tune.toml``): the identified
  scenario with each plant parameter drawn uniformly over its 95% interval;
- *true*: the same spec on the secret plant itself, nothing drawn.

Both tune the searched ADRC+ gains of the protocol (``bsrtrack.experiments.
equal_budget.search_space``) on ``tuned-adrc-plus``'s circle (150 s) for the
mean final-window e_d.  Each best controller then flies the secret plant on
``--eval-seeds`` fresh seeds (Table I random forces), nominal (no camera
error) and with the camera above; per plant and condition the median over
those seeds of the final-window e_d (``ed_ss``) and of the whole-run mean
e_d (``iae / duration``).  Prints, per condition and metric, the median over
the plants of each tuning's value, their ratio, and the per-plant ratios'
median and max; writes ``rows.json`` and ``summary.json``.
"""

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def tune_config(table, scenario, budget, randomize=True):
    """The `TuneConfig` of an ``identify`` tune table on ``scenario`` with ``budget``."""
    from bsrtrack.experiments.tune import Cost, Param, TuneConfig
    params = tuple(Param(k, v["low"], v["high"], v["log"]) for k, v in table["params"].items())
    return TuneConfig(scenarios=(scenario,), params=params,
                      randomize=table["randomize"] if randomize else {},
                      sampler=table["sampler"], seed=table["seed"], batch=table["batch"],
                      cost=Cost(**table["cost"]), **budget)


def flown(scenario, overrides, seeds, camera=None):
    """Median over ``seeds`` of the final-window e_d and of the whole-run mean e_d [m] of
    ``scenario`` with the controller ``overrides``, and the fraction of runs lost."""
    from bsrtrack.batch import simulate_batch
    from bsrtrack.experiments.tune import _lost
    from bsrtrack.scenario import scenario_from_dict
    d = scenario.to_dict()
    if camera:
        d["camera"] = {**d["camera"], **camera}
    sc = scenario_from_dict(d)
    n = len(seeds)
    over = {k: np.full((n,) + np.shape(v), v, dtype=float) for k, v in overrides.items()}
    b = simulate_batch(sc, np.asarray(seeds, dtype=np.int64), over, threads=1)
    ed = np.asarray(b.metrics["ed_ss"], float)
    whole = np.asarray(b.metrics["iae"], float) / sc.simulation.duration
    return {"ed_ss": float(np.median(ed)), "ed_run": float(np.median(whole)),
            "lost": float(np.mean(_lost(b)))}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--plants", type=int, default=20)
    ap.add_argument("--first", type=int, default=0, help="first plant of the 20 drawn")
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--trials", type=int, default=16)
    ap.add_argument("--polish", type=int, default=8)
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--eval-seeds", type=int, default=32)
    ap.add_argument("--out", default="results/ident-tune")
    args = ap.parse_args(argv)
    from bsrtrack.experiments.cluster import open_client
    from bsrtrack.experiments.tune import tune
    from bsrtrack.ident.evaluate import CAMERA, secret_plants, secret_scenario, simulated_log
    from bsrtrack.ident.excite import Plan, design_path, plan_scenario, write_csv
    from bsrtrack.ident.fit import PARAMS
    from bsrtrack.ident.identify import identified_scenario, identify, tune_table
    from bsrtrack.scenario import load_scenario, scenario_from_dict
    base = load_scenario("tuned-adrc-plus")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    budget = {"trials": args.trials, "polish": args.polish, "seeds": args.seeds,
              "first_seed": 2_000_000, "heldout_seeds": 4, "heldout_first_seed": 1_000_000}
    eval_seeds = 3_000_000 + np.arange(args.eval_seeds)
    plants = secret_plants(base.plant.as_array(), 20, args.seed)
    first = args.first
    rows = []
    with tempfile.TemporaryDirectory() as tmp, open_client(workers=1, quiet=True) as client:
        plan = Plan(duration=300.0)
        write_csv(Path(tmp) / "plan.csv", design_path(plan))
        psc = plan_scenario(base, Path(tmp) / "plan.csv", plan)
        for i in range(first, min(first + args.plants, len(plants))):
            plant = plants[i]
            t0 = time.perf_counter()
            log = Path(tmp) / f"plant{i:02d}.csv"
            simulated_log(secret_scenario(psc, plant, seed=args.seed + i), log)
            r = identify([str(log)], base, figures=False, progress=lambda s: None)
            ident = identified_scenario(r, base)
            d = base.to_dict()
            d["plant"] = dict(zip(PARAMS, map(float, plant), strict=True))
            secret = scenario_from_dict(d)
            table = tune_table(r, ident)
            row = {"plant": i, "truth": plant.tolist(),
                   "estimate": [r["estimates"][n]["value"] for n in PARAMS]}
            for name, sc, rand in (("identified", ident, True), ("true", secret, False)):
                res = tune(tune_config(table, sc, budget, rand), Path(tmp) / f"t{i}-{name}",
                           client=client, progress=False, plots=False)
                row[name] = {"params": res.best_params, "train_cost": res.best_value,
                             "nominal": flown(secret, res.best_overrides, eval_seeds),
                             "camera": flown(secret, res.best_overrides, eval_seeds, CAMERA)}
            row["seconds"] = time.perf_counter() - t0
            rows.append(row)
            print(f"plant {i}: " + "; ".join(
                f"{c} e_d final {1000 * row['identified'][c]['ed_ss']:.2f} vs "
                f"{1000 * row['true'][c]['ed_ss']:.2f} mm, whole-run "
                f"{1000 * row['identified'][c]['ed_run']:.2f} vs "
                f"{1000 * row['true'][c]['ed_run']:.2f} mm" for c in ("nominal", "camera"))
                + f" ({row['seconds']:.0f} s)", flush=True)
            (out / "rows.json").write_text(json.dumps(rows, indent=1))
    summary = {"plants": len(rows), "budget": budget, "eval_seeds": args.eval_seeds}
    for c in ("nominal", "camera"):
        for m in ("ed_ss", "ed_run"):
            a = np.array([row["identified"][c][m] for row in rows])
            b = np.array([row["true"][c][m] for row in rows])
            s = {"median_identified": float(np.median(a)), "median_true": float(np.median(b)),
                 "ratio_of_medians": float(np.median(a) / np.median(b)),
                 "per_plant_ratio_median": float(np.median(a / b)),
                 "per_plant_ratio_max": float(np.max(a / b))}
            summary[f"{c}.{m}"] = s
            print(f"{c} {m}: median {1000 * s['median_identified']:.2f} mm tuned on identified, "
                  f"{1000 * s['median_true']:.2f} mm on true: ratio {s['ratio_of_medians']:.3f}"
                  f"; per plant median {s['per_plant_ratio_median']:.3f}, max "
                  f"{s['per_plant_ratio_max']:.3f}")
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
