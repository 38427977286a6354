"""Running a comparison: its cells, one `run_cell`, the summary and the results folder.

A cell is one controller on one path under one condition, over the draws
``0 .. n-1`` of the spec's draw set (`bsrtrack.experiments.comparison.definitions.draws`):
draw ``i`` runs on disturbance seed ``i`` with the same plant factors, start
pose and current direction for every controller.  Compiled controllers run a
cell as one batch (in this process, or as a Dask task on a given scheduler);
a controller that runs in Python runs it draw by draw in worker processes,
only on its ``cells`` where the spec gives them.

A run *loses the path* when its status is not ``tracking``
(`bsrtrack.status.is_lost`): e_d above the spec's ``lost`` threshold at any
control instant of the final window, or diverged or failed.  Reported per
cell (`distribution`): median, p95, p99, max of the final-window mean e_d,
fraction lost, fraction diverged, and the whole run: the settle time (e_d
within 5 cm for 10 s), the largest e_d and its p95 after settling, the
integral of e_d and the fraction of the run off the path (``WHOLE_RUN``).

The results folder holds ``comparison.json`` (the summary), ``runs.parquet``
(one row per run: `runs_table`), ``COMPARISON.md`` and the figures
(`bsrtrack.experiments.comparison.render`), ``spec.toml`` and
``provenance.json``.
"""

import dataclasses
import time
from pathlib import Path

import numpy as np

from ...errors import ConfigError
from ...io import atomic_write_json, atomic_write_text, provenance, read_json, results_dir
from ...scenario import load_scenario
from ...status import finished, is_lost
from ...trajectories import check_feasible
from .definitions import PLANT_FIELDS, WHOLE_RUN, draws

__all__ = ["METRICS", "RUNS_FILE", "SUMMARY_FILE", "cell_scenario", "draw_overrides",
           "run_cell", "run_compiled", "run_python", "run_comparison", "merge",
           "distribution", "pool", "current_feasible", "current_split", "check_paths",
           "feasibility", "runs_table", "read_runs", "completed", "batch_distribution",
           "solve_stats", "run_in_processes"]

#: Per-run metrics of the runs table (names of `SimulationResult.metrics`).
METRICS = ("ed_ss", "ed_ss_max", "ed_rmse", "iae", "itae", "etheta_max", "etheta_ss_max",
           "settling_time", "effort", "smoothness", "saturated_fraction",
           "settle_time", "ed_max_settled", "ed_p95_settled", "off_path_fraction")
#: Solver figures of an NMPC run in Python (per run).
SOLVES = ("solve_time_p50", "solve_time_p95", "solve_time_max", "nmpc_failed_solves", "solves")
RUNS_FILE = "runs.parquet"
SUMMARY_FILE = "comparison.json"
#: Trace columns kept for the plots (``decimate`` > 0).
TRACE_COLUMNS = ("t", "x", "y", "xr", "yr", "e_d", "f1", "f2", "f3", "f4")


# --- one cell ------------------------------------------------------------------

def cell_scenario(spec, controller, path, condition=None, trajectory=None):
    """The scenario of one cell, before the per-draw values (`draw_overrides`).

    The spec's base scenario with the run length, final window and lost
    threshold, the condition's overrides, the path's trajectory (or
    ``trajectory``) and start pose, and ``controller``; the controllers'
    model is the base scenario's plant, whatever the condition does to the
    plant.
    """
    sets = [f"simulation.duration={spec.duration_of(path)}",
            f"simulation.steady_window={spec.window}"]
    if spec.lost is not None:
        sets.append(f"simulation.lost_distance={spec.lost}")
    if condition is not None:
        sets += list(spec.conditions[condition].set)
    sc = load_scenario(spec.base, sets)
    entry = spec.paths.get(path)
    traj = trajectory if trajectory is not None else entry.trajectory
    initial = sc.initial if entry is None or entry.initial is None else \
        dataclasses.replace(sc.initial, pose=entry.initial)
    return dataclasses.replace(sc, trajectory=traj, controller=controller, initial=initial,
                               model=_nominal(spec.base), name=f"{path}/{condition}")


def _nominal(base):
    """The base scenario's plant: what the controllers assume."""
    return load_scenario(base).plant


def draw_overrides(spec, sc, condition, d, idx):
    """Per-draw overrides of a cell for draws ``idx`` of ``d`` (what the condition draws)."""
    drawn = spec.conditions[condition].draw
    nominal = sc.nominal_model
    over = {}
    if "plant" in drawn:
        for j, f in enumerate(PLANT_FIELDS):
            over[f"plant.{f}"] = getattr(nominal, f) * d["factors"][idx, j]
    if "current" in drawn:
        over["disturbance.current.velocity"] = spec.current_speed * np.c_[
            np.cos(d["current_dir"][idx]), np.sin(d["current_dir"][idx])]
    if "pose" in drawn:
        row = sc.trajectory.table(np.array([0.0]))[0]
        off, b = d["offset"][idx], d["bearing"][idx]
        over["initial.pose"] = np.c_[row[0] + off * np.cos(b), row[1] + off * np.sin(b),
                                     row[6] + d["heading"][idx]]
    return over


def _spec_draws(spec, n=None):
    return draws(spec.draws if n is None else n, seed=spec.seed, lo=spec.mismatch[0],
                 hi=spec.mismatch[1])


def run_cell(spec, controller, path, condition, n, d=None, workers=2, progress=None):
    """Run one cell: ``controller`` on ``path`` under ``condition``, draws ``0 .. n-1``.

    Parameters
    ----------
    spec : ComparisonSpec
    controller, path, condition : str
        Names in ``spec``.
    n : int
        Draws (at most the spec's).
    d : dict, optional
        The spec's draws (`definitions.draws`; computed when None).
    workers : int
        Worker processes for a controller that runs in Python.
    progress : callable, optional
        ``progress(line)`` for the Python runs.

    Returns
    -------
    dict
        ``metrics`` (name -> float array of n, NaN where a run gives none),
        ``status`` (n `bsrtrack.status.RunStatus` values), ``failed_solves``
        (float array of the NMPC's failed solves per run, NaN where the
        controller counts none), ``traces`` (``(n, rows, TRACE_COLUMNS)`` when
        the spec's ``decimate`` > 0, else None) and ``seconds`` (wall time).
    """
    from ...batch import simulate_batch
    t0 = time.perf_counter()
    d = _spec_draws(spec) if d is None else d
    cfg = spec.controllers[controller].config
    sc = cell_scenario(spec, cfg, path, condition)
    idx = np.arange(n)
    over = draw_overrides(spec, sc, condition, d, idx)
    traces = None
    if cfg.compiled:
        keep = {"keep": "decimated", "decimate": spec.decimate} if spec.decimate else {}
        b = simulate_batch(sc, idx, over, progress=False, **keep)
        metrics = {k: np.asarray(v, dtype=float) for k, v in b.metrics.items()}
        status = np.asarray(b.status)
        if spec.decimate:
            traces = b.traces[:, :, [b.names.index(c) for c in TRACE_COLUMNS]]
    else:
        from ...scenario import ScenarioEditor
        editor = ScenarioEditor(sc, over)
        jobs = [(editor.with_values({k: v[i] for k, v in over.items()}), i, spec.decimate)
                for i in range(n)]
        outs = run_in_processes(_python_run, jobs, workers, progress, f"{controller}: ")
        keys = sorted({k for m, _, _ in outs for k in m})
        metrics = {k: np.array([m.get(k, np.nan) for m, _, _ in outs], dtype=float)
                   for k in keys}
        status = np.array([s for _, s, _ in outs])
        if spec.decimate:
            traces = np.array([tr for _, _, tr in outs])
    failed = metrics.get("nmpc_failed_solves", np.full(n, np.nan))
    return {"metrics": metrics, "status": status, "failed_solves": failed, "traces": traces,
            "seconds": time.perf_counter() - t0}


def _python_run(args):
    """One run in Python (a worker process): its numeric metrics, status and trace."""
    from ...simulation import simulate
    sc, seed, decimate = args
    res = simulate(sc, seed=seed, record_every=decimate, progress=None)
    met = {k: (np.nan if v is None else float(v)) for k, v in res.metrics.items()
           if v is None or (isinstance(v, (int, float, np.number)) and not isinstance(v, bool))}
    trace = res.trace[:, [res.names.index(c) for c in TRACE_COLUMNS]] if decimate else None
    return met, res.status, trace


def run_in_processes(fn, jobs, workers=2, progress=None, label=""):
    """``[fn(job) for job in jobs]`` on ``workers`` forked processes tied to this
    one, in order, with a progress line every tenth of the jobs."""
    from ..._procs import process_pool
    t0 = time.perf_counter()
    with process_pool(workers) as pool:
        outs = []
        for j, o in enumerate(pool.map(fn, jobs, chunksize=1), 1):
            outs.append(o)
            if progress and (j % max(len(jobs) // 10, 1) == 0 or j == len(jobs)):
                progress(f"  {label}{j}/{len(jobs)} ({time.perf_counter() - t0:.0f} s)")
    return outs


# --- every cell ------------------------------------------------------------------

def _plan(spec, compiled):
    """``(controller, path, condition, draws)`` of every cell of the compiled (or the
    Python) controllers, controller by controller."""
    jobs = []
    for cname, entry in spec.controllers.items():
        if bool(entry.config.compiled) != compiled:
            continue
        n = spec.draws_of(cname)
        if compiled or not entry.cells:
            jobs += [(cname, p, c, n) for p, c in spec.cells()]
            continue
        for key, share in entry.cells.items():
            p, _, c = key.rpartition("/")
            if p in spec.paths and c in spec.conditions:
                jobs.append((cname, p, c, max(int(round(share * n)), 1)))
    return [j for j in jobs if j[3] > 0]


def run_compiled(spec, d=None, progress=None, scheduler=None):
    """Every compiled controller on every cell; ``{(controller, path, condition): cell}``
    (`run_cell`'s dicts).  ``scheduler``: the cells run as tasks on that Dask
    scheduler instead of one after the other in this process."""
    d = _spec_draws(spec) if d is None else d
    jobs = _plan(spec, compiled=True)
    if scheduler:
        from ..cluster import open_client
        with open_client(scheduler, quiet=True) as client:
            futs = [client.submit(run_cell, spec, *j, d, pure=False) for j in jobs]
            outs = client.gather(futs)
    else:
        outs = []
        for j, job in enumerate(jobs):
            outs.append(run_cell(spec, *job, d))
            last = j + 1 == len(jobs) or jobs[j + 1][0] != job[0]
            if progress and last:
                done = [o for (cn, *_), o in zip(jobs, outs, strict=False) if cn == job[0]]
                progress(f"  {job[0]}: {job[3]} draws x {len(done)} cells "
                         f"({sum(o['seconds'] for o in done):.0f} s)")
    return {tuple(j[:3]): o for j, o in zip(jobs, outs, strict=True)}


def run_python(spec, d=None, workers=2, progress=None):
    """Every controller that runs in Python on its cells (draw by draw in ``workers``
    processes); ``{(controller, path, condition): cell}``."""
    from ...nmpc import NMPCConfig, require_casadi
    d = _spec_draws(spec) if d is None else d
    if any(isinstance(e.config, NMPCConfig) and not e.config.compiled
           for e in spec.controllers.values()):
        require_casadi()  # one line before any run, not a traceback in a worker
    return {tuple(j[:3]): run_cell(spec, *j, d, workers=workers, progress=progress)
            for j in _plan(spec, compiled=False)}


# --- what a cell gives ---------------------------------------------------------------

def completed(status):
    """Runs that ended normally (status "tracking" or "lost"), not diverged or failed."""
    return finished(status)


def _triple(cell):
    """``(ed, ok, whole)`` of a cell: final-window e_d, completed, and per draw the lost
    flags (`is_lost`) and ``WHOLE_RUN``."""
    m, status = cell["metrics"], cell["status"]
    return (m["ed_ss"], completed(status),
            {"lost": is_lost(status), **{k: np.asarray(m[k], dtype=float) for k in WHOLE_RUN}})


def _median(v):
    v = np.asarray(v, dtype=float)
    v = v[np.isfinite(v)]
    return float(np.median(v)) if v.size else float("nan")


def distribution(ed, ok, lost, whole=None):
    """Median, p95, p99, max [m] of final-window e_d, fraction lost and diverged,
    and (``whole``: arrays of ``WHOLE_RUN`` per draw) the whole-run figures.

    ``ok``: the runs that completed (`completed`); the others count as
    diverged (which includes failed).  ``lost``: per run, `is_lost` of its
    status.  Whole run: median and p95 of the settle time over the draws
    that settled (a draw that never settles counts as settling at infinity
    in ``settle_p95`` and ``settle_median``) and the fraction that never
    did; medians of the p95 and the largest e_d after settling, of the
    integral of e_d and of the fraction of the run off the path.
    """
    ed = np.asarray(ed, dtype=float)
    ok = np.asarray(ok, dtype=bool)
    lost = np.asarray(lost, dtype=bool)
    fin = ed[ok & np.isfinite(ed)]
    q = np.percentile(fin, [50, 95, 99]) if fin.size else [np.nan] * 3
    out = {"n": int(len(ed)), "median": float(q[0]), "p95": float(q[1]), "p99": float(q[2]),
           "max": float(fin.max()) if fin.size else float("nan"),
           "lost": float(lost.mean()), "diverged": float((~ok).mean())}
    if whole is not None:
        st = np.asarray(whole["settle_time"], dtype=float)
        st = np.where(np.isfinite(st), st, np.inf)
        # Inverted-CDF quantiles: no interpolation toward a draw that never settled (inf).
        sm, s95 = (np.quantile(st, [0.5, 0.95], method="inverted_cdf") if st.size
                   else (np.nan, np.nan))
        out.update({"settle_median": float(sm), "settle_p95": float(s95),
                    "never_settled": float(np.isinf(st).mean()),
                    "p95_settled_median": _median(whole["ed_p95_settled"]),
                    "max_settled_median": _median(whole["ed_max_settled"]),
                    "iae_median": _median(whole["iae"]),
                    "off_path_median": _median(whole["off_path_fraction"])})
    return out


def batch_distribution(batch):
    """`distribution` of a `bsrtrack.BatchResult` (its statuses decide what is lost)."""
    return distribution(batch.metrics["ed_ss"], completed(batch.status), is_lost(batch.status),
                        batch.metrics)


def pool(results, paths, sets, conditions):
    """Distributions over all draws of all paths of each set, per controller and condition.

    ``results``: ``{(controller, path, condition): (ed, ok, whole)}``; ``sets``:
    ``{set: [path, ...]}``.  Only the paths a controller ran count (the NMPC may
    run a subset), and the number of runs pooled is part of each entry.
    """
    out = {}
    for set_name, names in sets.items():
        for c in sorted({k[0] for k in results}):
            for cond in conditions:
                keys = [(c, p, cond) for p in names if p in paths and (c, p, cond) in results]
                if not keys:
                    continue
                ed = np.concatenate([np.asarray(results[k][0], dtype=float) for k in keys])
                ok = np.concatenate([np.asarray(results[k][1], dtype=bool) for k in keys])
                whole = {w: np.concatenate([np.asarray(results[k][2][w]) for k in keys])
                         for w in ("lost", *WHOLE_RUN)}
                out[f"{set_name}|{c}|{cond}"] = {**distribution(ed, ok, whole["lost"], whole),
                                                 "paths": [k[1] for k in keys]}
    return out


def solve_stats(metrics):
    """Solve times of a cell of NMPC runs in Python: the median over runs of each run's
    p50 and p95 and the largest [ms] (NaN where the runs did not time their solves),
    failed solves and solves."""
    def ms(fn, key):
        v = np.asarray(metrics.get(key, []), dtype=float)
        v = v[np.isfinite(v)]
        return float(fn(v) * 1e3) if v.size else float("nan")

    def total(key):
        return int(np.nansum(np.asarray(metrics.get(key, [0]), dtype=float)))
    return {"p50_ms": ms(np.median, "solve_time_p50"), "p95_ms": ms(np.median, "solve_time_p95"),
            "max_ms": ms(np.max, "solve_time_max"), "failures": total("nmpc_failed_solves"),
            "solves": total("solves")}


# --- paths: refused, labelled, and the current's effect -------------------------------

def check_paths(spec):
    """Refuse (ConfigError naming the path and the limit) any infeasible path that is
    not a mission (missions are labelled instead: `feasibility`)."""
    sc = load_scenario(spec.base)
    for name, entry in spec.paths.items():
        if entry.set == "missions":
            continue
        ok, msg = check_feasible(entry.trajectory, spec.duration_of(name), sc.plant,
                                 sc.thrusters)
        if not ok:
            raise ConfigError(f"path {name!r}: {msg}")


def feasibility(spec):
    """Per mission: its feasibility label (``check_feasible`` over the run) and what
    shaping did to it (`bsrtrack.shaping.ShapingReport.as_dict`)."""
    from ...controller import ADRCPlusConfig
    from ...simulation import planned_trajectory
    out = {}
    for name, entry in spec.paths.items():
        if entry.set != "missions":
            continue
        sc = cell_scenario(spec, ADRCPlusConfig(), name)
        ok, msg = check_feasible(entry.trajectory, sc.simulation.duration, sc.plant,
                                 sc.thrusters)
        out[name] = {"feasible": bool(ok), "message": msg,
                     "shaping": planned_trajectory(sc)[1].as_dict()}
    return out


def _current_conditions(spec):
    return [c for c, cond in spec.conditions.items() if "current" in cond.draw]


def current_feasible(spec, d, n):
    """Per path, which of draws ``0 .. n-1`` a drawn current leaves feasible.

    In draw ``i``'s current (``spec.current_speed`` towards ``d["current_dir"][i]``)
    the robot must point along the path's course through the water, which
    turns fast where the path's velocity nearly cancels the current;
    `check_feasible` with that current says whether it stays within the yaw
    limits (for a mission: of the shaped path it is flown on).  Returns
    ``{path: bool array of n}``.
    """
    from ...shaping import shape
    sc = load_scenario(spec.base)
    cur = spec.current_speed * np.c_[np.cos(d["current_dir"][:n]), np.sin(d["current_dir"][:n])]
    # A mission is judged as it is flown: shaped (in still water, as every run shapes it).
    flown = {name: shape(e.trajectory, spec.duration_of(name), sc.plant, sc.thrusters)[0]
             if e.set == "missions" else e.trajectory for name, e in spec.paths.items()}
    return {name: np.array([check_feasible(traj, spec.duration_of(name), sc.plant,
                                           sc.thrusters, current=(float(cx), float(cy)))[0]
                            for cx, cy in cur])
            for name, traj in flown.items()}


def current_split(results, feasible, conditions=("current",)):
    """Per cell of a current condition, the fraction of draws the current makes
    infeasible and the fraction lost among the feasible and among the infeasible
    draws."""
    out = {}
    for (c, p, cond), (ed, ok, whole) in results.items():
        if cond not in conditions or p not in feasible:
            continue
        f = feasible[p][:len(ed)]
        lost = np.asarray(whole["lost"], dtype=bool)
        key = f"{c}|{p}" if len(conditions) == 1 else f"{c}|{p}|{cond}"
        out[key] = {"n": int(len(ed)), "infeasible": float((~f).mean()),
                    "lost_feasible": float(lost[f].mean()) if f.any() else float("nan"),
                    "lost_infeasible": float(lost[~f].mean()) if (~f).any()
                    else float("nan"),
                    "max_feasible": float(np.max(np.asarray(ed, float)[f & ok]))
                    if (f & ok).any() else float("nan")}
    return out


# --- the runs table ---------------------------------------------------------------------

def runs_table(spec_sets, cells, lost_threshold):
    """One row per run of ``cells`` (``{(controller, path, condition): cell}``): a
    `pyarrow.Table`.

    Columns: ``controller``, ``path``, ``set`` (``design``, ``held-out`` or
    ``missions``: ``spec_sets``, path -> set), ``condition``, ``draw`` and
    ``seed`` (draw ``i`` runs on seed ``i``), ``status`` (``tracking``,
    ``lost``, ``diverged``, ``failed``: `bsrtrack.status.RunStatus`),
    ``failed_solves`` (the NMPC's failed solves in the run; null for
    controllers that have none) and the metrics of ``METRICS`` (``ed_ss`` [m]:
    final-window mean e_d, NaN where the run diverged; the whole-run metrics
    ``settle_time`` [s], ``ed_p95_settled`` and ``ed_max_settled`` [m], ``iae``
    [m s], ``off_path_fraction``; the others as `SimulationResult.metrics`).
    """
    import pyarrow as pa
    names = ("controller", "path", "set", "condition", "draw", "seed", "status",
             "failed_solves", *METRICS)
    cols = {k: [] for k in names}
    for (cname, p, c), cell in cells.items():
        status = [str(s) for s in cell["status"]]
        n = len(status)
        cols["controller"] += [cname] * n
        cols["path"] += [p] * n
        cols["set"] += [spec_sets.get(p, "held-out")] * n
        cols["condition"] += [c] * n
        cols["draw"] += list(range(n))
        cols["seed"] += list(range(n))
        cols["status"] += status
        failed = np.asarray(cell["failed_solves"], dtype=float)
        cols["failed_solves"] += [int(v) if np.isfinite(v) else None for v in failed]
        for m in METRICS:
            cols[m] += np.asarray(cell["metrics"].get(m, np.full(n, np.nan)),
                                  dtype=float).tolist()
    types = {"draw": pa.int64(), "seed": pa.int64(), "failed_solves": pa.int64(),
             **dict.fromkeys(METRICS, pa.float64())}
    units = ("ed_ss, ed_ss_max, ed_rmse, ed_p95_settled, ed_max_settled: m; settle_time, "
             "settling_time: s; iae: m s; itae: m s^2; etheta_max, etheta_ss_max: rad")
    return pa.table({k: pa.array(v, type=types.get(k, pa.string())) for k, v in cols.items()},
                    metadata={"bsrtrack.units": units,
                              "bsrtrack.lost_threshold_m": str(lost_threshold)})


def read_runs(folder):
    """The cells of ``folder``'s runs table: ``{(controller, path, condition): cell}``
    (`run_cell`'s dicts without traces) and ``{path: set}``."""
    import pyarrow.parquet as pq

    from ...status import RunStatus
    path = Path(folder) / RUNS_FILE
    if not path.is_file():
        raise ConfigError(f"{folder} holds no {RUNS_FILE}")
    cols = pq.read_table(path).to_pydict()
    rows, sets = {}, {}
    for i, key in enumerate(zip(cols["controller"], cols["path"], cols["condition"],
                                strict=True)):
        rows.setdefault(key, []).append(i)
        sets[key[1]] = cols["set"][i]
    cells = {}
    for key, ix in rows.items():
        failed = [cols["failed_solves"][i] for i in ix]
        cells[key] = {"metrics": {m: np.array([cols[m][i] for i in ix], dtype=float)
                                  for m in METRICS},
                      "status": np.array([RunStatus(cols["status"][i]) for i in ix]),
                      "failed_solves": np.array([np.nan if v is None else v for v in failed],
                                                dtype=float),
                      "traces": None, "seconds": 0.0}
    return cells, sets


# --- the whole comparison ------------------------------------------------------------------

def _summary(spec, cells, sets, d, elapsed, compiled_s, cost, solve, feas):
    """comparison.json's content from the cells."""
    results = {k: _triple(v) for k, v in cells.items()}
    paths = {p: spec.paths[p] for p in spec.paths}
    by_set = {s: [p for p in spec.paths if sets.get(p) == s] for s in ("held-out", "missions",
                                                                        "design")}
    lost = spec.lost if spec.lost is not None else load_scenario(spec.base) \
        .simulation.lost_distance
    conds = list(spec.conditions)
    draws_of = {c: spec.draws_of(c) for c in spec.controllers}
    current = _current_conditions(spec)
    split = current_split(results, current_feasible(spec, d, spec.draws), tuple(current)) \
        if current else {}
    missions = by_set["missions"]
    return {"title": spec.title, "spec": spec.name, "draws": spec.draws,
            "draw_seed": spec.seed, "controller_draws": draws_of,
            "nmpc_draws": draws_of.get("nmpc", 0), "lost_threshold_m": lost,
            "duration_s": spec.duration, "window_s": spec.window, "elapsed_s": elapsed,
            "compiled_s": compiled_s, "conditions": conds,
            "condition_paths": {c: list(v.paths) for c, v in spec.conditions.items()
                                if v.paths},
            "design": by_set["design"], "held_out": by_set["held-out"], "missions": missions,
            "durations_s": {p: spec.duration_of(p) for p in paths},
            "mission_duration_s": max((spec.duration_of(p) for p in missions), default=0.0),
            "feasibility": feas,
            "cells": {"|".join(k): distribution(v[0], v[1], v[2]["lost"], v[2])
                      for k, v in results.items()},
            "pooled": pool(results, paths, {s: v for s, v in by_set.items() if v}, conds),
            "current_split": split, "current_speed_ms": spec.current_speed, "cost": cost,
            "counts_failed_solves": sorted({k[0] for k, v in cells.items()
                                            if np.isfinite(v["failed_solves"]).any()}),
            "nmpc_solve": {"|".join(k): v for k, v in solve.items()}}


def run_comparison(spec, out=None, overwrite=False, progress=print, workers=2,
                   scheduler=None, fmt="png", dpi=None):
    """Run every cell of ``spec`` and write its results folder; returns the summary.

    Parameters
    ----------
    spec : ComparisonSpec
    out : path, optional
        The results folder (None: ``bsrtrack-results/compare/<UTC time>/``).
    overwrite : bool
        Replace an earlier results folder in ``out``.
    progress : callable, optional
        ``progress(line)`` per controller and stage; None: quiet.
    workers : int
        Worker processes for controllers that run in Python.
    scheduler : str, optional
        Run the compiled cells on this Dask scheduler.
    fmt, dpi
        Format and resolution of the trace plots (``decimate`` > 0).

    Returns
    -------
    dict
        The content of comparison.json.
    """
    t_start = time.perf_counter()
    check_paths(spec)
    d = _spec_draws(spec)
    cells = run_compiled(spec, d, progress, scheduler)
    t_compiled = time.perf_counter() - t_start
    python = run_python(spec, d, workers, progress)
    cells.update(python)
    cost = {}
    for (cname, _, _), cell in cells.items():
        k = cost.setdefault(cname, {"seconds": 0.0, "runs": 0, "failed_solves": 0})
        k["seconds"] += cell["seconds"]
        k["runs"] += len(cell["status"])
        k["failed_solves"] += int(np.nansum(cell["failed_solves"]))
    solve = {k: solve_stats(v["metrics"]) for k, v in python.items()}
    elapsed = time.perf_counter() - t_start
    sets = {p: e.set for p, e in spec.paths.items()}
    summary = _summary(spec, cells, sets, d, elapsed, t_compiled, cost, solve,
                       feasibility(spec))
    write_folder(out, spec, summary, cells, sets, overwrite, fmt=fmt, dpi=dpi)
    if progress:
        progress(f"{sum(len(c['status']) for c in cells.values())} runs in {elapsed:.0f} s")
    return summary


def write_folder(out, spec, summary, cells, sets, overwrite=False, folder=None, fmt="png",
                 dpi=None):
    """comparison.json, provenance.json, runs.parquet (`runs_table`), spec.toml,
    COMPARISON.md, the ECDF figures and (traces kept) the trace plots, staged and
    moved into ``out`` (or written into ``folder`` as they are)."""
    from ...io import atomic_write_parquet
    from . import render

    def write(dest):
        atomic_write_json(dest / SUMMARY_FILE, summary)
        atomic_write_parquet(dest / RUNS_FILE,
                             runs_table(sets, cells, summary["lost_threshold_m"]))
        atomic_write_text(dest / "spec.toml", spec.source)
        atomic_write_json(dest / "provenance.json",
                          provenance("compare", "completed", draws=summary["draws"],
                                     draw_seed=summary["draw_seed"], spec=spec.name,
                                     controller_draws=summary["controller_draws"]))
        atomic_write_text(dest / "COMPARISON.md", render.report(summary))
        render.ecdf(dest, {k: _triple(v) for k, v in cells.items()}, summary)
        traced = {k: v["traces"] for k, v in cells.items() if v.get("traces") is not None}
        if traced:
            render.trace_plots(dest, traced, spec.draws, fmt, dpi or 120)
    if folder is not None:
        write(Path(folder))
        return
    with results_dir(out, label="compare", overwrite=overwrite) as staging:
        write(staging)


def merge(out, other, progress=print):
    """Add the cells of the comparison in folder ``other`` (for instance the NMPC, run
    separately on the same draws) to the one in ``out``; rewrites its files.

    Both must have run the same spec on the same draws (``out``'s spec.toml
    decides the paths, conditions and their tables).
    """
    from .spec import load_spec
    out, other = Path(out), Path(other)
    for folder in (out, other):
        if not (folder / SUMMARY_FILE).is_file():
            raise ConfigError(f"{folder} holds no comparison (no {SUMMARY_FILE})")
    summary = read_json(out / SUMMARY_FILE)
    extra = read_json(other / SUMMARY_FILE)
    if extra["draw_seed"] != summary["draw_seed"]:
        raise ConfigError(f"{other} used draw seed {extra['draw_seed']}, {out} "
                          f"{summary['draw_seed']}: cells of different draw sets "
                          "cannot be merged")
    if extra["draws"] != summary["draws"]:
        raise ConfigError(f"{other} used {extra['draws']} draws, {out} {summary['draws']}: "
                          "cells of different draw sets cannot be merged")
    cells, sets = read_runs(out)
    more, more_sets = read_runs(other)
    cells.update(more)
    sets.update(more_sets)
    spec = load_spec(out / "spec.toml")
    spec = dataclasses.replace(
        spec.select(controllers=[c for c in spec.controllers if c in {k[0] for k in cells}],
                    paths=[p for p in spec.paths if p in sets]),
        draws=summary["draws"], seed=summary["draw_seed"], name=summary["spec"])
    solve = {tuple(k.split("|")): v for k, v in {**summary.get("nmpc_solve", {}),
                                                   **extra.get("nmpc_solve", {})}.items()}
    cost = {**summary.get("cost", {}), **extra.get("cost", {})}
    feas = {**summary.get("feasibility", {}), **extra.get("feasibility", {})}
    merged = _summary(spec, cells, sets, _spec_draws(spec), summary["elapsed_s"]
                      + extra["elapsed_s"], summary["compiled_s"] + extra["compiled_s"],
                      cost, solve, feas)
    merged["controller_draws"] = {**summary["controller_draws"], **extra["controller_draws"]}
    merged["nmpc_draws"] = max(summary["nmpc_draws"], extra["nmpc_draws"])
    merged["merged_from"] = str(other)
    write_folder(out, spec, merged, cells, sets, folder=out)
    if progress:
        progress(f"merged {other} into {out}")
    return merged
