"""Fair comparisons: controllers x trajectories x conditions x seeds.

Every cell runs the same base scenario (plant, allocator, disturbance,
sampling) with one controller, one trajectory and one condition (a list of
scenario overrides), over the same seeds.  The controllers' nominal model is
pinned to the base plant before the condition is applied, so a condition
that changes ``plant.*`` is a model mismatch for model-based controllers.
Compiled controllers run as one batch per cell; the NMPC runs seed by seed
in worker processes.

Outputs: ``compare.csv`` (one row per controller, trajectory, condition, with
``M_mean`` and ``M_std`` for each metric and ``n_seeds``), ``compare.md``
(the same table, main columns) and plots of trajectories, e_d(t) over the
seeds, and propeller forces.
"""

import csv
import dataclasses
import io
import os
import time
from importlib import resources
from pathlib import Path

import numpy as np

from .._procs import process_pool
from .._progress import bar, compile_notice, note
from .._validate import integer, positive
from ..checks import controller_step_time
from ..config import build, read_toml, read_toml_file
from ..errors import ConfigError
from ..io import atomic_savefig, atomic_write_json, atomic_write_text, provenance, results_dir
from ..scenario import (
    _build_controller,
    _build_trajectory,
    apply_overrides,
    load_scenario,
)
from ..simulation import simulate
from ..status import RunStatus, finished

#: Metrics reported for every cell (names of SimulationResult.metrics).
METRICS = ("ed_ss", "ed_ss_max", "ed_rmse", "iae", "itae", "etheta_max", "etheta_ss_max",
           "settling_time", "effort", "smoothness", "saturated_fraction", "compute_us_per_step",
           "settle_time", "ed_max_settled", "ed_p95_settled", "off_path_fraction")



@dataclasses.dataclass(frozen=True)
class CompareTable:
    """The ``[compare]`` table of a comparison file.

    Attributes
    ----------
    base : str
        The scenario every cell starts from (plant, thrusters, camera, ...).
    seeds : int
        Seeds per cell.
    duration : float
        Simulated time of every run [s].
    steady_window : float
        Final part of a run the ``*_ss`` metrics average over [s].
    decimate : int
        Trace rows kept: every ``decimate``-th period.
    """

    base: str = "paper-straight-los"
    seeds: int = 20
    duration: float = 80.0
    steady_window: float = 20.0
    decimate: int = 10

    def __post_init__(self):
        integer(self, "seeds", 1, 10**9)
        integer(self, "decimate", 1, 10**9)
        positive(self, "duration", "steady_window")


@dataclasses.dataclass(frozen=True)
class CompareFile:
    """A comparison file: ``[compare]`` and the named ``[controllers.NAME]``,
    ``[trajectories.NAME]`` and ``[conditions.NAME]`` tables.

    Attributes
    ----------
    compare : CompareTable
    controllers : dict
        Name -> a ``[controller]`` table of a scenario (with ``type``).
    trajectories : dict
        Name -> a ``[trajectory]`` table (with ``kind``), optionally ``initial`` (a pose).
    conditions : dict
        Name -> ``{ set = ["KEY=VALUE", ...] }``.
    """

    compare: CompareTable = dataclasses.field(default_factory=CompareTable)
    controllers: dict = dataclasses.field(default_factory=dict)
    trajectories: dict = dataclasses.field(default_factory=dict)
    conditions: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class CompareConfig:
    """A parsed comparison file (see ``compare_default.toml``)."""

    base: str
    seeds: int
    duration: float
    steady_window: float
    decimate: int
    controllers: dict
    trajectories: dict  # name -> (trajectory table, initial pose)
    conditions: dict  # name -> list of overrides
    source: str = ""  # the file's text, copied into the results folder


def default_config_path():
    """The comparison shipped with the package."""
    return resources.files("bsrtrack") / "experiments" / "compare_default.toml"


def load_compare_config(path=None):
    """Parse and validate a comparison TOML file (the default if None)."""
    source = str(path) if path else "compare_default.toml"
    if path:
        data = read_toml_file(path, "comparison file")
        text = Path(path).read_text(encoding="utf-8-sig")
    else:
        text = default_config_path().read_text(encoding="utf-8")
        data = read_toml(text, source)
    spec = build(CompareFile, data, "")
    for key in ("controllers", "trajectories", "conditions"):
        if not getattr(spec, key):
            raise ConfigError(f"{source}: needs at least one entry in [{key}.NAME]")
    c = spec.compare
    controllers = {}
    for name, table in data["controllers"].items():
        controllers[name] = _build_controller(table, f"controllers.{name}")
    trajectories = {}
    for name, table in data["trajectories"].items():
        table = dict(table)
        initial = table.pop("initial", None)
        _build_trajectory(dict(table), f"trajectories.{name}")  # validate now
        trajectories[name] = (table, initial)
    conditions = {}
    for name, table in data["conditions"].items():
        sets = table.get("set", [])
        if not isinstance(sets, list) or not all(isinstance(s, str) for s in sets):
            raise ConfigError(f"conditions.{name}.set must be a list of 'KEY=VALUE' strings")
        conditions[name] = sets
    cfg = CompareConfig(base=c.base, seeds=c.seeds, duration=c.duration,
                        steady_window=c.steady_window, decimate=c.decimate,
                        controllers=controllers,
                        trajectories=trajectories, conditions=conditions, source=text)
    for tname in trajectories:  # every cell must build
        for cond in conditions:
            cell_scenario(cfg, next(iter(controllers.values())), tname, cond)
    return cfg


def cell_scenario(cfg, controller, trajectory, condition):
    """The scenario of one cell (controller config, trajectory name, condition name)."""
    table, initial = cfg.trajectories[trajectory]
    base = load_scenario(cfg.base, [f"simulation.duration={cfg.duration}",
                                    f"simulation.steady_window={cfg.steady_window}"])
    data = base.to_dict()
    data["model"] = dict(data["plant"])  # controllers keep the nominal model
    data["trajectory"] = dict(table)
    if initial is not None:
        data["initial"]["pose"] = list(initial)
    data = apply_overrides(data, cfg.conditions[condition])
    from ..scenario import scenario_from_dict
    data.pop("controller")
    sc = scenario_from_dict(data)
    return dataclasses.replace(sc, controller=controller,
                               name=f"{trajectory}/{condition}")


def _run_python_seed(args):
    sc, seed, decimate = args
    res = simulate(sc, seed=seed, record_every=decimate, progress=None)
    met = dict(res.metrics)
    met["compute_us_per_step"] = met.get("controller_us_per_step", float("nan"))
    cols = [res.names.index(c) for c in ("t", "x", "y", "xr", "yr", "e_d", "f1", "f2", "f3", "f4")]
    return met, res.trace[:, cols], res.status


def run_cell_compiled(sc, seeds, decimate):
    from ..batch import simulate_batch
    batch = simulate_batch(sc, np.arange(seeds), keep="decimated", decimate=decimate,
                           progress=None)
    met = {k: np.asarray(v, dtype=float) for k, v in batch.metrics.items()}
    met["compute_us_per_step"] = np.full(seeds, controller_step_time(sc, 2000))
    cols = [batch.names.index(c) for c in ("t", "x", "y", "xr", "yr", "e_d", "f1", "f2", "f3", "f4")]
    return met, batch.traces[:, :, cols], np.asarray(batch.status)


def run_compare(cfg, out=None, overwrite=False, progress=True, workers=None, fmt="png",
                dpi=None):
    """Run every cell, write compare.csv, compare.md and the plots; returns the rows.

    ``out`` None writes ``bsrtrack-results/compare/<UTC time>/``; ``progress``
    True shows a bar over the runs and a line per stage on stderr; plots in
    ``fmt`` (png, pdf, svg) at ``dpi`` (default 120).
    """
    if any(not c.compiled for c in cfg.controllers.values()):
        from ..nmpc import require_casadi
        require_casadi()
    with results_dir(out, label="compare", overwrite=overwrite) as staging:
        if progress:
            compile_notice(batch=True)
        rows, elapsed = _run_cells(cfg, staging, progress, workers, fmt, dpi or 120)
    if progress:
        note(f"compare.csv, compare.md and plots in {elapsed:.0f} s")
    return rows


def _run_cells(cfg, out, progress, workers, fmt, dpi):
    t_start = time.perf_counter()
    cells = [(c, t, k) for c in cfg.controllers for t in cfg.trajectories for k in cfg.conditions]
    results = {}
    python_jobs = []
    ticker = bar(len(cells) * cfg.seeds, "compare", unit="run") if progress else None
    try:
        for cname, tname, kname in cells:
            sc = cell_scenario(cfg, cfg.controllers[cname], tname, kname)
            if sc.controller.compiled:
                results[(cname, tname, kname)] = run_cell_compiled(sc, cfg.seeds, cfg.decimate)
                if ticker is not None:
                    ticker.update(cfg.seeds)
            else:
                python_jobs.append(((cname, tname, kname), sc))
        if python_jobs:
            workers = workers or min(os.cpu_count() or 1, 2)
            args = [(sc, seed, cfg.decimate) for _, sc in python_jobs for seed in range(cfg.seeds)]
            if progress:
                note(f"{len(args)} runs of uncompiled controllers on {workers} processes")
            with process_pool(workers) as pool:
                outs = []
                for o in pool.map(_run_python_seed, args, chunksize=1):
                    outs.append(o)
                    if ticker is not None:
                        ticker.update(1)
            for n, (key, _) in enumerate(python_jobs):
                chunk = outs[n * cfg.seeds:(n + 1) * cfg.seeds]
                met = {k: np.array([c[0][k] if c[0][k] is not None else np.nan for c in chunk],
                                   dtype=float) for k in chunk[0][0] if k in METRICS}
                traces = np.array([c[1] for c in chunk])
                results[key] = (met, traces, np.array([c[2] for c in chunk]))
    finally:
        if ticker is not None:
            ticker.close()
    rows = _rows(cfg, results)
    elapsed = time.perf_counter() - t_start
    _write_tables(out, rows, cfg, elapsed)
    _write_runs(out, cfg, results)
    _plots(out, cfg, results, fmt, dpi)
    atomic_write_text(out / "compare.toml", cfg.source)
    atomic_write_json(out / "provenance.json", provenance(
        "compare", "completed", seeds=list(range(cfg.seeds)), base=cfg.base,
        diverged_runs=int(sum(r["n_diverged"] for r in rows))))
    return rows, elapsed


def _write_runs(out, cfg, results):
    """Every run's metrics, one row per controller, trajectory, condition and seed (Parquet)."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    cols = {"controller": [], "scenario": [], "condition": [], "seed": [], "status": []}
    cols.update({m: [] for m in METRICS})
    for (cname, tname, kname), (met, _, status) in results.items():
        n = len(status)
        cols["controller"] += [cname] * n
        cols["scenario"] += [tname] * n
        cols["condition"] += [kname] * n
        cols["seed"] += list(range(n))
        cols["status"] += [str(v) for v in status]
        for m in METRICS:
            cols[m] += [float(v) for v in np.asarray(met.get(m, np.full(n, np.nan)), dtype=float)]
    pq.write_table(pa.table(cols), out / "runs.parquet", compression="zstd")


def _rows(cfg, results):
    rows = []
    for (cname, tname, kname), (met, _, status) in results.items():
        ok = finished(status)
        row = {"controller": cname, "scenario": tname, "condition": kname,
               "n_seeds": len(ok), "n_diverged": int((~ok).sum()),
               "n_lost": int((np.asarray(status) == RunStatus.LOST).sum())}
        for m in METRICS:
            v = np.asarray(met.get(m, np.full(len(ok), np.nan)), dtype=float)
            v = v[~np.isnan(v)]
            row[f"{m}_mean"] = float(v.mean()) if v.size else float("nan")
            row[f"{m}_std"] = float(v.std()) if v.size else float("nan")
        rows.append(row)
    return rows


def _write_tables(out, rows, cfg, elapsed):
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]))
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(out / "compare.csv", buf.getvalue())
    atomic_write_text(out / "compare.md", render_markdown(rows, cfg, elapsed))


def render_markdown(rows, cfg, elapsed=None):
    """The comparison table in Markdown (main metrics, mean +- std over seeds)."""
    cols = [("ed_ss", "e_d final [mm]", 1e3, 1), ("ed_rmse", "e_d RMSE [mm]", 1e3, 1),
            ("etheta_max", "max abs e_theta [rad]", 1, 3),
            ("settling_time", "settling [s]", 1, 1), ("smoothness", "force TV [N/s]", 1, 2),
            ("saturated_fraction", "saturated [%]", 100, 1),
            ("compute_us_per_step", "compute [us/step]", 1, 1)]
    lines = [
        "# Controller comparison",
        "",
        f"Base scenario `{cfg.base}` (the as-printed robot, Table I disturbances, 50 Hz), "
        f"{cfg.seeds} seeds per cell, {cfg.duration:g} s runs, final {cfg.steady_window:g} s "
        "for e_d final; settling: last time e_d exceeded 0.1 m."
        + (f" Generated in {elapsed:.0f} s." if elapsed else ""),
        "",
        "| controller | trajectory | condition | " + " | ".join(c[1] for c in cols)
        + " | diverged |",
        "|" + "---|" * (len(cols) + 4),
    ]
    for r in rows:
        cells = []
        for key, _, scale, nd in cols:
            m, s = r[f"{key}_mean"] * scale, r[f"{key}_std"] * scale
            cells.append("n/a" if m != m else f"{m:.{nd}f} +- {s:.{nd}f}")
        lines.append(f"| {r['controller']} | {r['scenario']} | {r['condition']} | "
                     + " | ".join(cells) + f" | {r['n_diverged']}/{r['n_seeds']} |")
    return "\n".join(lines) + "\n"


def _plots(out, cfg, results, fmt="png", dpi=120):
    from ..plots import REFERENCE, _plt, line_style
    plt = _plt()
    pdir = out / "plots"
    pdir.mkdir(exist_ok=True)
    styles = {c: line_style(i) for i, c in enumerate(cfg.controllers)}  # same in every plot
    for tname in cfg.trajectories:
        for kname in cfg.conditions:
            keys = [(c, tname, kname) for c in cfg.controllers if (c, tname, kname) in results]
            fig, axs = plt.subplots(1, 3, figsize=(15, 4.6), layout="constrained")
            for key in keys:
                tr = results[key][1]  # (seeds, rows, [t, x, y, xr, yr, e_d, f1..f4])
                st = styles[key[0]]
                t = tr[0, :, 0]
                axs[0].plot(tr[0, :, 1], tr[0, :, 2], lw=0.9, label=key[0], **st)
                ed = tr[:, :, 5]
                axs[1].plot(t, ed.mean(axis=0), lw=0.9, label=key[0], **st)
                axs[1].fill_between(t, ed.min(axis=0), ed.max(axis=0), color=st["color"],
                                    alpha=0.15, lw=0)
                axs[2].plot(t, tr[0, :, 6], lw=0.7, label=key[0], **st)
            ref = results[keys[0]][1][0]
            axs[0].plot(ref[:, 3], ref[:, 4], lw=0.8, label="reference", **REFERENCE)
            axs[0].set_aspect("equal", adjustable="datalim")
            axs[0].set_title("path (seed 0)")
            axs[0].set_xlabel("x [m]")
            axs[0].set_ylabel("y [m]")
            axs[1].set_yscale("log")
            axs[1].set_title(f"e_d: mean, band = min..max over {cfg.seeds} seeds")
            axs[1].set_xlabel("t [s]")
            axs[1].set_ylabel("e_d [m]")
            axs[2].set_title("propeller 1 force (seed 0)")
            axs[2].set_xlabel("t [s]")
            axs[2].set_ylabel("f1 [N]")
            for a in axs:
                a.grid(True, lw=0.3)
                a.legend(fontsize=7, loc="upper right")
            fig.suptitle(f"{tname}, {kname}")
            atomic_savefig(fig, pdir / f"{tname}-{kname}.{fmt}", dpi=dpi)
            plt.close(fig)
