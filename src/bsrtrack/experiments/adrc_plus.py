"""ADRC+ evaluation: ablation, model mismatch against the NMPC, convergence, compute.

All on the as-printed robot with the paper's initial conditions and
disturbances (``adrc-plus-straight``, ``adrc-plus-circle``), over the same
seeds.  Mismatch: every plant parameter scaled by its own factor drawn
uniformly from [0.5, 1.5] per seed, while every controller keeps the
nominal (Table I) model.
"""

import dataclasses
import time

import numpy as np

from .._procs import process_pool
from .._progress import bar, compile_notice, note
from ..batch import simulate_batch
from ..checks import controller_step_time
from ..io import atomic_write_json, atomic_write_text, provenance, results_dir
from ..model import BSRParams
from ..scenario import load_scenario
from ..status import finished

PATHS = ("straight", "circle")
LOST = 0.15  # [m] final-window e_d above which a run has lost the path
PLANT_FIELDS = ("m11", "m22", "m33", "d11", "d22", "d33")

#: (label, base preset stem, overrides): one option off at a time.
ABLATION = (
    ("ADRC+ (all options)", "adrc-plus-{p}", []),
    ("without reference feed-forward (TD output tracked)", "adrc-plus-{p}",
     ["controller.feedforward=false"]),
    ("without sideslip compensation", "adrc-plus-{p}", ["controller.sideslip=false"]),
    ("without yaw feed-forward (yaw TD)", "adrc-plus-{p}", ["controller.yaw_feedforward=false"]),
    ("azimuth yaw reference instead of LOS", "adrc-plus-{p}", ["controller.yaw_reference=azimuth"]),
    ("ESOs fed commanded inputs (no anti-windup)", "adrc-plus-{p}",
     ["controller.eso_input=commanded"]),
    ("Euler ESO instead of ZOH", "adrc-plus-{p}", ["controller.eso=euler"]),
    ("without the surge gate (forward surge despite heading error)", "adrc-plus-{p}",
     ["controller.surge_gate=0"]),
    ("without the speed margin (no cap above the reference speed)", "adrc-plus-{p}",
     ["controller.speed_margin=0"]),
    ("without the yaw braking curve (linear yaw PD)", "adrc-plus-{p}",
     ["controller.yaw_brake=0"]),
    ("without the yaw acceleration feed-forward", "adrc-plus-{p}",
     ["controller.yaw_accel_feedforward=false"]),
    ("without the sideslip-rate feed-forward", "adrc-plus-{p}",
     ["controller.slip_rate_feedforward=false"]),
    ("without the sideslip filter (the measured slip as it is)", "adrc-plus-{p}",
     ["controller.slip_filter=0"]),
    ("without station keeping (hold_radius = 0)", "adrc-plus-{p}",
     ["controller.hold_radius=0"]),
    ("without the current observer (LOS over ground)", "adrc-plus-{p}",
     ["controller.current_gain=0"]),
    ("with yaw priority in the allocator instead of eq. 8's scaling", "adrc-plus-{p}",
     ["controller.yaw_priority=true"]),
    ("with the target-rate feed-forward (0.5 s filter)", "adrc-plus-{p}",
     ["controller.target_rate=0.5"]),
    ("yaw gains of Table II (per degree)", "adrc-plus-{p}",
     ["controller.yaw.r0=200", "controller.yaw.kp=25", "controller.yaw.kd=10",
      "controller.yaw.wo=20", "controller.yaw.b0=16.55", "controller.yaw.units=deg"]),
    ("the paper's framework, LOS reading (paper-{p}-los)", "paper-{p}-los", []),
)


def mismatch_overrides(n, seed=2024):
    """Per-run plant parameters: each Table I value times U[0.5, 1.5]."""
    rng = np.random.default_rng(seed)
    nominal = BSRParams()
    return {f"plant.{f}": getattr(nominal, f) * rng.uniform(0.5, 1.5, n) for f in PLANT_FIELDS}


def _summary(metrics):
    out = {k: float(np.nanmean(metrics[k])) for k in
           ("ed_ss", "ed_ss_max", "etheta_ss_max", "etheta_max", "settling_time", "surge_ss",
            "saturated_fraction")}
    out["settling_time_worst"] = float(np.nanmax(metrics["settling_time"]))
    return out


def run_ablation(seeds, progress=None, ticker=None):
    """Each variant on the nominal plant, and its losses under random mismatch."""
    rows = []
    over = mismatch_overrides(seeds)
    for label, base, overrides in ABLATION:
        row = {"reading": label.replace("{p}", "*")}
        for p in PATHS:
            sc = load_scenario(base.format(p=p), overrides)
            row[p] = _summary(simulate_batch(sc, seeds, progress=None).metrics)
            mis = simulate_batch(sc, seeds, over, progress=None)
            done = finished(mis.status)
            lost = ~done | ~(mis.metrics["ed_ss"] <= LOST)
            row[p]["mismatch_lost"] = float(lost.mean())
            row[p]["mismatch_ed_max"] = float(np.nanmax(mis.metrics["ed_ss"]))
            if ticker is not None:
                ticker.update(2 * seeds)
        rows.append(row)
    return rows


def _nmpc_run(args):
    from ..simulation import simulate
    sc, seed = args
    res = simulate(sc, seed=seed, record_every=0, progress=None)
    return res.metrics


def run_nmpc(seeds, plants, progress=None, workers=2, ticker=None):
    """NMPC (nominal model) on both paths; ``plants`` None or one BSRParams per seed."""
    from ..nmpc import NMPCConfig
    jobs = []
    for p in PATHS:
        base = load_scenario(f"adrc-plus-{p}")
        base = dataclasses.replace(base, controller=NMPCConfig(solver="ipopt"),
                                   model=BSRParams())  # IPOPT: its solve times are reported
        for i in range(seeds):
            sc = base if plants is None else dataclasses.replace(base, plant=plants[i])
            jobs.append((sc, i))
    mets = []
    with process_pool(workers) as pool:
        for m in pool.map(_nmpc_run, jobs):
            mets.append(m)
            if ticker is not None:
                ticker.update(1)
    out = {}
    for j, p in enumerate(PATHS):
        chunk = mets[j * seeds:(j + 1) * seeds]
        out[p] = {k: float(np.nanmean([m[k] if m[k] is not None else np.nan for m in chunk]))
                  for k in ("ed_ss", "etheta_ss_max", "settling_time", "solve_time_mean",
                            "solve_time_max")}
        out[p]["solve_times_median"] = float(np.median([m["solve_time_mean"] for m in chunk]))
    if progress:
        note(f"  nmpc: {len(jobs)} runs")
    return out


def step_time_us(name="adrc-plus-circle", n=20000):
    """Median wall time of the ADRC+ ``step()`` from Python [us]."""
    return controller_step_time(name, n)


def evaluate(out=None, seeds=20, nmpc=True, overwrite=False, progress=True):
    """Run the ADRC+ evaluation; writes ADRC_PLUS.md and adrc_plus.json.

    ``out`` None writes ``bsrtrack-results/adrc-plus/<UTC time>/``.
    """
    if nmpc:
        from ..nmpc import require_casadi
        require_casadi()
    with results_dir(out, label="adrc-plus", overwrite=overwrite) as staging:
        if progress:
            compile_notice(batch=True)
        t0 = time.perf_counter()
        n_runs = (2 * len(ABLATION) + 1) * len(PATHS) * seeds + (2 * len(PATHS) * seeds if nmpc else 0)
        ticker = bar(n_runs, "adrc-plus", unit="run") if progress else None
        try:
            ablation = run_ablation(seeds, progress, ticker)
            over = mismatch_overrides(seeds)
            mismatch = {}
            for p in PATHS:
                mismatch[p] = _summary(
                    simulate_batch(load_scenario(f"adrc-plus-{p}"), seeds, over,
                                   progress=None).metrics)
                if ticker is not None:
                    ticker.update(seeds)
            result = {"seeds": seeds, "ablation": ablation, "adrc_plus_mismatch": mismatch,
                      "adrc_plus_step_us": step_time_us()}
            if nmpc:
                plants = [BSRParams(**{f: float(over[f"plant.{f}"][i]) for f in PLANT_FIELDS})
                          for i in range(seeds)]
                result["nmpc_nominal"] = run_nmpc(seeds, None, progress, ticker=ticker)
                result["nmpc_mismatch"] = run_nmpc(seeds, plants, progress, ticker=ticker)
        finally:
            if ticker is not None:
                ticker.close()
        result["elapsed_s"] = time.perf_counter() - t0
        atomic_write_json(staging / "adrc_plus.json", result)
        atomic_write_text(staging / "ADRC_PLUS.md", render(result))
        atomic_write_json(staging / "provenance.json",
                          provenance("adrc-plus", "completed", seeds=list(range(seeds))))
    if progress:
        note(f"ADRC_PLUS.md in {result['elapsed_s']:.0f} s")
    return result


def _lost(cell):
    if "mismatch_lost" not in cell:
        return "n/a"
    return f"{100 * cell['mismatch_lost']:.0f}% / {_mm(cell['mismatch_ed_max'])} mm"


def _mm(x):
    return f"{1e3 * x:.2f}"


def render(r):
    nom = r["ablation"][0]
    lines = [
        "# ADRC+ on the as-printed robot",
        "",
        f"`bsrtrack adrc-plus`, {r['seeds']} seeds per cell, the paper's initial conditions and "
        "Table I disturbances, 150 s runs (final 30 s for the `_ss` values). Mismatch: every plant "
        "parameter times its own U[0.5, 1.5] factor per seed; the controllers keep Table I.",
        "",
        "## Result",
        "",
        "| | straight | circle |",
        "|---|---|---|",
        f"| ADRC+ e_d final, nominal [mm] | {_mm(nom['straight']['ed_ss'])} | {_mm(nom['circle']['ed_ss'])} |",
        f"| ADRC+ e_d final, mismatch [mm] | {_mm(r['adrc_plus_mismatch']['straight']['ed_ss'])} | "
        f"{_mm(r['adrc_plus_mismatch']['circle']['ed_ss'])} |",
        f"| ADRC+ max abs e_theta, final 30 s [rad] | {nom['straight']['etheta_ss_max']:.4f} | "
        f"{nom['circle']['etheta_ss_max']:.4f} |",
        f"| ADRC+ settling to e_d < 0.1 m, mean (worst seed) [s] | "
        f"{nom['straight']['settling_time']:.1f} ({nom['straight'].get('settling_time_worst', float('nan')):.1f}) | "
        f"{nom['circle']['settling_time']:.1f} ({nom['circle'].get('settling_time_worst', float('nan')):.1f}) |",
    ]
    if "nmpc_nominal" in r:
        n0, n1 = r["nmpc_nominal"], r["nmpc_mismatch"]
        lines += [
            f"| NMPC e_d final, nominal [mm] | {_mm(n0['straight']['ed_ss'])} | {_mm(n0['circle']['ed_ss'])} |",
            f"| NMPC e_d final, mismatch [mm] | {_mm(n1['straight']['ed_ss'])} | {_mm(n1['circle']['ed_ss'])} |",
            f"| NMPC solve time, mean [ms] | {1e3 * n0['straight']['solve_time_mean']:.2f} | "
            f"{1e3 * n0['circle']['solve_time_mean']:.2f} |",
        ]
    lines += [
        "",
        f"ADRC+ compute: {r['adrc_plus_step_us']:.1f} us per `step()` from Python (median)."
        + (f" NMPC: {1e3 * r['nmpc_nominal']['circle']['solve_time_mean']:.1f} ms per solve, "
           f"{1e3 * r['nmpc_nominal']['circle']['solve_time_mean'] / r['adrc_plus_step_us'] * 1e3:.0f} "
           "times more; re-solving every 20 periods it still averages "
           f"{1e6 * r['nmpc_nominal']['circle']['solve_time_mean'] / 20:.0f} us per period."
           if "nmpc_nominal" in r else ""),
        "",
        "## Ablation (one option changed at a time)",
        "",
        "Nominal plant: mean over the seeds; random mismatch (same draws as above): fraction "
        f"of runs that lose the path (e_d > {LOST} m) and the worst e_d.",
        "",
        "| variant | straight e_d [mm] | straight max e_theta [rad] | straight settling [s] | "
        "straight lost / worst, mismatch | circle e_d [mm] | circle max e_theta [rad] | "
        "circle settling [s] | circle lost / worst, mismatch |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in r["ablation"]:
        s, c = row["straight"], row["circle"]
        lines.append(f"| {row['reading']} | {_mm(s['ed_ss'])} | {s['etheta_ss_max']:.4f} | "
                     f"{s['settling_time']:.1f} | {_lost(s)} | {_mm(c['ed_ss'])} | "
                     f"{c['etheta_ss_max']:.4f} | {c['settling_time']:.1f} | {_lost(c)} |")
    return "\n".join(lines) + "\n"
