"""The NMPC ablation: each of the NMPC's ingredients changed alone, under random mismatch.

``bsrtrack protocol --nmpc-ablation``: the shipped NMPC (``tuned-nmpc``) and
one variant per row of `NMPC_ABLATION`, each on the protocol's design
straight line and circle under its ``mismatch`` condition (drawn plant
factors and start poses), on the protocol's first ``n`` draws.
"""

import dataclasses
import time

from ..io import atomic_write_json, atomic_write_text, provenance, results_dir
from .comparison.render import _fmt
from .comparison.runner import _triple, distribution, run_cell, solve_stats
from .comparison.spec import _entry, load_spec

__all__ = ["NMPC_ABLATION", "nmpc_ablation"]

#: NMPC ingredients, one changed at a time from the default (label, options).
NMPC_ABLATION = (
    ("shipped (tuned-nmpc): 24 s / 0.8 s, EKF with disturbance states, compiled RTI, "
     "every 0.2 s", {}),
    ("IPOPT to convergence (CasADi), the reference", {"solver": "ipopt"}),
    ("3 Gauss-Newton iterations per solve", {"iterations": 3}),
    ("8 s horizon in 0.4 s intervals (the first version's)", {"horizon": 8.0, "dt": 0.4}),
    ("finite-difference velocities, no disturbance states", {"estimator": "difference"}),
    ("re-solved every 0.4 s", {"resolve_every": 20}),
    ("force-change weight / 10", {"r_rate_scale": 0.1}),
    ("terminal cost x10", {"terminal_weight_scale": 10.0}),
)


def nmpc_ablation(out, n=10, workers=2, progress=print, overwrite=False, variants=None,
                  spec=None):
    """Each NMPC ingredient's effect under random mismatch on the design straight and
    circle (``n`` draws each, drawn poses); writes NMPC_ABLATION.md and .json.

    ``spec``: the comparison whose ``nmpc`` controller, ``straight`` and ``circle``
    paths, ``mismatch`` condition and draws it varies (default: the protocol).
    ``variants``: indices into `NMPC_ABLATION` (default: all).
    """
    spec = (spec or load_spec("protocol")).select(["nmpc"], ["straight", "circle"])
    spec = dataclasses.replace(spec, conditions={"mismatch": spec.conditions["mismatch"]})
    base = spec.controllers["nmpc"].config
    paths = list(spec.paths)
    rows = []
    for label, opts in NMPC_ABLATION if variants is None else [NMPC_ABLATION[i] for i in variants]:
        t0 = time.perf_counter()
        cfg = dict(opts)
        for key in ("r_rate", "terminal_weight"):  # scales of the shipped weight
            if f"{key}_scale" in cfg:
                cfg[key] = getattr(base, key) * cfg.pop(f"{key}_scale")
        entry = _entry(spec.controllers["nmpc"], dataclasses.replace(base, **cfg))
        variant = dataclasses.replace(spec, controllers={"nmpc": entry})
        row = {"variant": label, "options": opts, "config": cfg}
        for p in paths:
            cell = run_cell(variant, "nmpc", p, "mismatch", n, workers=workers)
            ed, ok, whole = _triple(cell)
            stats = solve_stats(cell["metrics"])
            row[p] = {**distribution(ed, ok, whole["lost"], whole),
                      **{f"solve_{k}": v for k, v in stats.items() if k.endswith("ms")},
                      "failures": stats["failures"], "solves": stats["solves"]}
        rows.append(row)
        if progress:
            progress(f"  {label}: {time.perf_counter() - t0:.0f} s")
    with results_dir(out, label="nmpc-ablation", overwrite=overwrite) as staging:
        _write_ablation(staging, rows, paths, n)
    return rows


def _ms(v):
    """Solve times of an ablation row; the compiled NMPC does not time its solves
    (see BENCHMARKS.md, bench/nmpc_speed.py)."""
    if v["solve_p50_ms"] != v["solve_p50_ms"]:
        return "compiled: bench/nmpc_speed.py"
    return f"{v['solve_p50_ms']:.1f} / {v['solve_p95_ms']:.1f} / {v['solve_max_ms']:.0f}"


def _write_ablation(out, rows, paths, n):
    atomic_write_json(out / "provenance.json", provenance("nmpc-ablation", "completed", draws=n))
    atomic_write_json(out / "nmpc_ablation.json", {"draws": n, "variants": rows})
    lines = ["# NMPC ablation", "",
             f"Random mismatch (every plant parameter x U[0.5, 1.5]), drawn initial poses, {n} "
             "draws per path (design paths); e_d final-window mean; solve times per solve, the "
             "median over runs of each run's p50 / p95, and the largest.", "",
             "| variant | path | median [mm] | p95 [mm] | max [mm] | lost | solve p50 / p95 / max [ms] "
             "| failed solves |", "|---|---|---|---|---|---|---|---|"]
    for row in rows:
        for p in paths:
            v = row[p]
            of = f" of {v['solves']}" if v["solves"] else ""  # the compiled NMPC does not count them
            lines.append(f"| {row['variant']} | {p} | {_fmt(v['median'])} | {_fmt(v['p95'])} | "
                         f"{_fmt(v['max'])} | {100 * v['lost']:.0f}% | {_ms(v)} | "
                         f"{v['failures']}{of} |")
    atomic_write_text(out / "NMPC_ABLATION.md", "\n".join(lines) + "\n")
