"""Reproduce Section IV: run the presets, the alternative readings, write the report.

``reproduce(out)`` runs the four required presets (as printed and as read)
plus the line-of-sight reading, writes each one's figures, ``summary.json``
and ``REPORT.md``.  The alternatives table re-runs the scenarios with one
reading changed at a time (overrides), so every choice in the presets is
backed by a measured run.
"""

import contextlib
import os
import statistics
import time
from datetime import UTC, datetime

from .._procs import process_pool
from .._progress import bar, compile_notice, note
from .._version import __version__
from ..io import atomic_write_json, atomic_write_text, provenance, results_dir
from ..results import write_run
from ..scenario import load_scenario
from ..simulation import simulate

#: What the paper reports (Section IV).
PAPER = {
    "straight": {"ed_ss": 0.087, "etheta_max": 0.0016, "surge_ss": 0.15},
    "circle": {"ed_ss": 0.059, "etheta_mean": 0.030, "surge_ss": 0.10},
}

PRESETS = ("paper-straight-as-printed", "paper-circle-as-printed", "paper-straight",
           "paper-circle", "paper-straight-los", "paper-circle-los")

_DEG_YAW = ["controller.yaw.units=deg"]
#: Alternative readings: (label, base preset stem, overrides).  "{p}" is
#: "straight" or "circle".
ALTERNATIVES = (
    ("as printed", "paper-{p}-as-printed", []),
    ("as printed, unlimited thrust (f in [-1e6, 1e6] N)", "paper-{p}-as-printed",
     ["thrusters.f_min=-1e6", "thrusters.f_max=1e6"]),
    ("yaw r0, b0 per degree", "paper-{p}-as-printed", _DEG_YAW),
    ("yaw per degree, a x10", "paper-{p}-as-printed", _DEG_YAW + ["thrusters.a=0.275"]),
    ("yaw per degree, a x20", "paper-{p}-as-printed", _DEG_YAW + ["thrusters.a=0.55"]),
    ("**yaw per degree, a x23 (paper-{p})**", "paper-{p}", []),
    ("yaw per degree, a x30", "paper-{p}", ["thrusters.a=0.825"]),
    ("paper-{p} with Euler ESO", "paper-{p}", ["controller.eso=euler"]),
    ("paper-{p} with ESO fed commanded inputs", "paper-{p}", ["controller.eso_input=commanded"]),
    ("paper-{p} with TDs starting at the reference", "paper-{p}", ["controller.td_init=reference"]),
    ("paper-{p} with Han's fal feedback (a1, a2, delta)", "paper-{p}",
     ["controller.x.feedback=fal", "controller.y.feedback=fal", "controller.yaw.feedback=fal"]),
    ("paper-{p} with TD rate bound delta = 0.14", "paper-{p}",
     ["controller.x.v_max=0.14", "controller.y.v_max=0.14"]),
    ("paper-{p} with 1 RK4 substep", "paper-{p}", ["simulation.substeps=1"]),
    ("as-printed plant, yaw sized + LOS (paper-{p}-los)", "paper-{p}-los", []),
    ("paper-{p}-los with Euler ESO", "paper-{p}-los", ["controller.eso=euler"]),
)

N_SEEDS = 20


def _say(progress, text):
    if progress is True:
        note(text)


def _tick(ticker):
    if ticker is not None:
        ticker.update(1)


def run_alternatives(progress=None, ticker=None):
    """Metrics of every alternative reading on both paths (no traces)."""
    rows = []
    for label, base, overrides in ALTERNATIVES:
        row = {"reading": label.replace("{p}", "*"), "overrides": overrides}
        for p in ("straight", "circle"):
            res = simulate(load_scenario(base.format(p=p), overrides), record_every=0)
            row[p] = {**res.summary(), "success": res.success, "message": res.message,
                      "status": res.status}
            _tick(ticker)
        rows.append(row)
    _say(progress, f"  {len(rows)} alternative readings x 2 paths")
    return rows


SEED_PRESETS = ("paper-straight", "paper-circle", "paper-straight-los", "paper-circle-los")


def run_seeds(progress=None, n=N_SEEDS, ticker=None):
    """ed_ss, e_theta and surge of the reproduction presets over ``n`` seeds."""
    out = {}
    for name in SEED_PRESETS:
        sc = load_scenario(name)
        runs = []
        for s in range(n):
            runs.append(simulate(sc, seed=s, record_every=0).metrics)
            _tick(ticker)
        out[name] = {k: (statistics.fmean(r[k] for r in runs), statistics.stdev(r[k] for r in runs))
                     for k in ("ed_ss", "etheta_ss_mean", "etheta_ss_max", "surge_ss")}
    _say(progress, f"  {n} seeds x {len(SEED_PRESETS)} presets")
    return out


def _write_preset(folder, res, options):
    write_run(folder, res, seed=res.scenario.simulation.seed, write_provenance=False, **options)


def _import_matplotlib():
    from ..plots import _plt
    _plt()


def reproduce(out=None, overwrite=False, figures=True, progress=True, fmt="png", dpi=None,
              unwrap_heading=False):
    """Run the reproduction and write figures, ``summary.json`` and ``REPORT.md``.

    Parameters
    ----------
    out : path, optional
        Output folder; refused if it already holds results unless
        ``overwrite`` (which replaces it as a whole).  Default:
        ``bsrtrack-results/reproduce/<UTC time>/`` and a ``latest`` link.
    figures : bool
        Write the figures (needs matplotlib), in ``fmt`` at ``dpi``.
    progress : bool
        A progress bar and one line per stage on stderr.

    Returns
    -------
    dict
        The summary written to ``summary.json``.
    """
    with results_dir(out, label="reproduce", overwrite=overwrite) as staging:
        if progress:
            compile_notice()
        t_start = time.perf_counter()
        results = {}
        options = {"figures": figures, "fmt": fmt, "dpi": dpi, "unwrap_heading": unwrap_heading}
        # One unit per run, plus one per preset folder written (trace and figures).
        n_units = 2 * len(PRESETS) + 2 * len(ALTERNATIVES) + len(SEED_PRESETS) * N_SEEDS
        ticker = bar(n_units, "reproduce", unit="run") if progress else None
        # Figures and traces are written by two workers while the metric runs go on.
        use_pool = figures and (os.cpu_count() or 1) >= 2 and hasattr(os, "fork")
        try:
            with process_pool(2) if use_pool else contextlib.nullcontext() as pool:
                if pool is not None:
                    for _ in range(2):
                        pool.submit(_import_matplotlib)  # while this process loads the kernels
                jobs = []
                for name in PRESETS:
                    t0 = time.perf_counter()
                    res = simulate(load_scenario(name))
                    results[name] = res
                    if pool is not None:
                        jobs.append(pool.submit(_write_preset, staging / name, res, options))
                    else:
                        _write_preset(staging / name, res, options)
                        _tick(ticker)
                    _tick(ticker)
                    _say(progress, f"{name}: {res.message}, ed_ss = "
                                   f"{_f(res.metrics['ed_ss'])} m "
                                   f"({time.perf_counter() - t0:.1f} s)")
                alternatives = run_alternatives(progress, ticker)
                seeds = run_seeds(progress, ticker=ticker)
                for job in jobs:
                    job.result()  # re-raises a worker's error
                    _tick(ticker)
        finally:
            if ticker is not None:
                ticker.close()
        statuses = {n: r.status for n, r in results.items()}
        summary = {
            "bsrtrack": __version__,
            "status": "completed",
            "seeds": {"presets": 0, "statistics": list(range(N_SEEDS))},
            "statuses": statuses,
            "scenarios": {n: r.summary() for n, r in results.items()},
        }
        atomic_write_json(staging / "summary.json", summary)
        atomic_write_json(staging / "alternatives.json", {"alternatives": alternatives, "seeds": {
            k: {m: {"mean": v[0], "std": v[1]} for m, v in d.items()} for k, d in seeds.items()}})
        report = render_report(results, alternatives, seeds, figures,
                               time.perf_counter() - t_start, fmt)
        atomic_write_text(staging / "REPORT.md", report)
        atomic_write_json(staging / "provenance.json",
                          provenance("reproduce", "completed", seeds=list(range(N_SEEDS)),
                                     statuses=statuses))
    _say(progress, f"REPORT.md, summary.json, traces{' and figures' if figures else ''} "
                   f"in {time.perf_counter() - t_start:.1f} s")
    return summary


# --- report ----------------------------------------------------------------

def _rel(ours, paper):
    return f"{100 * (ours - paper) / paper:+.1f}%"


def _f(x, nd=4):
    return "n/a" if x is None or x != x else f"{x:.{nd}f}"


def render_report(results, alternatives, seeds, figures, elapsed, fmt="png"):
    """REPORT.md text."""
    r = {n: res.metrics for n, res in results.items()}
    lines = [
        "# bsrtrack reproduction report",
        "",
        f"Generated by `bsrtrack reproduce` (bsrtrack {__version__}) on "
        f"{datetime.now(UTC):%Y-%m-%d %H:%M} UTC in {elapsed:.1f} s. "
        "Paper: \"Trajectory Tracking Control for a Biomimetic Spherical Robot Based on "
        "ADRC\", Section IV. All runs: 50 Hz controller, zero-order hold, RK4 plant, "
        "Table I disturbances redrawn every control period, seed 0 unless stated. "
        "Steady-state (`_ss`) values are over the final 30 s of a 150 s run; e_d is the "
        "distance to the reference point, e_theta the wrapped path heading minus psi.",
        "",
        "## The paper's numbers against ours",
        "",
        "| quantity | paper | paper-* (reproduction) | diff | as printed | LOS reading (as-printed plant) |",
        "|---|---|---|---|---|---|",
    ]
    for p in ("straight", "circle"):
        ours, ap, los = r[f"paper-{p}"], r[f"paper-{p}-as-printed"], r[f"paper-{p}-los"]
        pv = PAPER[p]
        lines.append(f"| {p}: e_d final [m] | {pv['ed_ss']} | {_f(ours['ed_ss'])} | "
                     f"{_rel(ours['ed_ss'], pv['ed_ss'])} | {_f(ap['ed_ss'])} | {_f(los['ed_ss'])} |")
        lines.append(f"| {p}: surge speed [m/s] | {pv['surge_ss']} | {_f(ours['surge_ss'])} | "
                     f"{_rel(ours['surge_ss'], pv['surge_ss'])} | {_f(ap['surge_ss'])} | "
                     f"{_f(los['surge_ss'])} |")
        if p == "straight":
            lines.append(f"| straight: max e_theta [rad] (final 30 s) | {pv['etheta_max']} | "
                         f"{_f(ours['etheta_ss_max'])} | {_rel(ours['etheta_ss_max'], pv['etheta_max'])} | "
                         f"{_f(ap['etheta_ss_max'])} | {_f(los['etheta_ss_max'])} |")
        else:
            lines.append(f"| circle: e_theta tends to [rad] (final 30 s mean abs) | {pv['etheta_mean']} | "
                         f"{_f(ours['etheta_ss_mean'])} | {_rel(ours['etheta_ss_mean'], pv['etheta_mean'])} | "
                         f"{_f(ap['etheta_ss_mean'])} | {_f(los['etheta_ss_mean'])} |")
        lines.append(f"| {p}: converged | yes | {'yes' if ours['converged'] else 'no'} | | "
                     f"{'yes' if ap['converged'] else 'no'} | {'yes' if los['converged'] else 'no'} |")
    lines += [
        "",
        f"Over {N_SEEDS} seeds (mean +- std):",
        "",
        "| preset | ed_ss [m] | etheta_ss_mean [rad] | etheta_ss_max [rad] | surge_ss [m/s] |",
        "|---|---|---|---|---|",
    ]
    for name, d in seeds.items():
        lines.append(f"| {name} | " + " | ".join(
            f"{d[k][0]:.4f} +- {d[k][1]:.4f}"
            for k in ("ed_ss", "etheta_ss_mean", "etheta_ss_max", "surge_ss")) + " |")
    lines += [
        "",
        "## Which reading each preset uses",
        "",
    ]
    for name, res in results.items():
        lines.append(f"- `{name}`: {res.scenario.reading}.")
    lines += [
        "",
        "Choices common to all presets (the paper does not state them): ESO = zero-order-hold "
        "current estimator; ESOs fed the wrench delivered after allocation; TDs start at the "
        "measured pose with zero rate; straight-line robot heading pi/4, circle robot heading 0; "
        "150 s runs; disturbances redrawn every 20 ms. Each is an option (docs/paper-notes.md) "
        "and its effect is in the alternatives table below.",
        "",
        "## What happens as printed, and why",
        "",
    ]
    for p in ("straight", "circle"):
        m = r[f"paper-{p}-as-printed"]
        lines.append(f"- `paper-{p}-as-printed` runs to the end without converging: e_d over the "
                     f"final 30 s averages {_f(m['ed_ss'], 3)} m (max {_f(m['ed_ss_max'], 3)} m), "
                     f"the heading never settles (mean |e_theta| {_f(m['etheta_ss_mean'], 2)} rad) "
                     f"and the allocator scales the demand in "
                     f"{100 * m['saturated_fraction']:.0f}% of the steps.")
    thr = results["paper-straight-as-printed"].scenario.thrusters
    unl = {p: alternatives[1][p] for p in ("straight", "circle")}
    deg = {p: alternatives[2][p] for p in ("straight", "circle")}
    lines += [
        "",
        "Two printed values break the yaw channel:",
        "",
        f"1. **Torque authority.** Eq. 5-8 bound the yaw moment to 4 f_static a = "
        f"{thr.yaw_limit:.3f} N m, i.e. {thr.yaw_limit / 4.0:.4f} rad/s^2 with m33 = 4, while a "
        "yaw loop with kp = 25, kd = 10 asks for tens of N m on any heading error. The demand "
        "is then scaled *proportionally* (eq. 8), so a saturated yaw demand also shrinks the "
        "surge force: position tracking is lost together with the heading.",
        f"2. **Yaw b0 = 16.55 in radians.** The true input gain is 1/m33 = 0.25 rad/s^2 per "
        "N m; 16.55 is 66 times larger, and per degree it would be 57.3/4 = 14.3. Taken in "
        "radians, the yaw loop does not track even with unlimited thrust: e_d "
        f"{_f(unl['straight']['ed_ss'], 3)} m (straight) and {_f(unl['circle']['ed_ss'], 3)} m "
        "(circle), see the second row below.",
        "",
        "Reading r0 and b0 per degree fixes 2 but not 1 (e_d "
        f"{_f(deg['straight']['ed_ss'], 2)} m and {_f(deg['circle']['ed_ss'], 2)} m). "
        "Raising the moment arm a fixes 1: convergence begins between x20 and x23, and x23 "
        "is the smallest change that reproduces both reported distance errors and speeds. "
        "It does not reproduce the heading: the azimuth to a reference only ~0.09 m ahead is "
        "pure pursuit with a 0.09 m look-ahead, so the heading snakes (max e_theta about "
        "0.19 rad on the straight line, against the paper's 0.0016). The line-of-sight reading "
        "on the as-printed robot gives the paper's straight-line numbers (e_d and e_theta) "
        "but drifts outward on the circle (the unactuated sway slips outward by m11 u r / d22 "
        "and the LOS blend corrects it only through a cross-track error), so it misses the "
        "circle's 0.059 m.",
        "",
        "The reported distance errors themselves are tracking-differentiator lag: on a ramp of "
        "speed V the TD output trails by 2 h0 V (0.090 m and 0.060 m); with the discrete update "
        "the controller's target is one step further on, (2 h0 - h) V = 0.087 m and 0.058 m.",
        "",
        "## Alternative readings (one change at a time)",
        "",
        "| reading | straight ed_ss [m] | straight max e_theta [rad] | straight surge [m/s] | "
        "circle ed_ss [m] | circle mean e_theta [rad] | circle surge [m/s] | converged (s / c) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in alternatives:
        s, c = row["straight"], row["circle"]
        lines.append(
            f"| {row['reading']} | {_f(s['ed_ss'])} | {_f(s['etheta_ss_max'])} | {_f(s['surge_ss'])} | "
            f"{_f(c['ed_ss'])} | {_f(c['etheta_ss_mean'])} | {_f(c['surge_ss'])} | "
            f"{'y' if s['converged'] else 'n'} / {'y' if c['converged'] else 'n'} |")
    lines += [
        "",
        "## Beyond the paper",
        "",
        "On the as-printed robot, ADRC+ (`bsrtrack adrc-plus`: reference feed-forward, LOS course "
        "with ESO sideslip compensation, yaw feed-forward, yaw gains sized to the torque limit) "
        "tracks both paths to under a millimetre, and `bsrtrack compare` puts the paper's ADRC "
        "next to PID, sliding-mode and NMPC baselines.",
    ]
    if figures:
        lines += ["", "## Figures", ""]
        for name in results:
            lines.append(f"- `{name}`: " + ", ".join(
                f"[{stem}]({name}/{stem}.{fmt})" for stem in
                ("trajectory", "errors", "surge", "yaw", "forces")))
        lines += ["", f"![paper-straight trajectory](paper-straight/trajectory.{fmt})",
                  f"![paper-circle trajectory](paper-circle/trajectory.{fmt})"]
    return "\n".join(lines) + "\n"
