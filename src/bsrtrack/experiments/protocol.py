"""The evaluation protocol: distributions over random draws, design and held-out paths.

Every controller runs on the as-printed robot (Table I, eq. 5-8, the paper's
disturbances, 50 Hz) over

- paths in two sets: ``DESIGN`` (what anything was designed or tuned on:
  the paper's straight line and circle, a tighter circle, and the figure-eight
  and sinusoid of the first comparison) and ``HELD_OUT`` (figure-eights of
  other sizes, sinusoids of other amplitudes and wavelengths, splines through
  random waypoints), each checked against the yaw-rate and yaw-acceleration
  limits (`bsrtrack.trajectories.check_feasible`) and refused if infeasible;
- conditions: ``nominal`` (Table I's random forces only), ``mismatch``
  (every plant parameter times its own U[lo, hi] factor per draw, both
  directions; the controllers keep Table I), ``current`` (a 3 cm/s current
  in a drawn direction) and ``camera`` (3 mm / 5 mrad noise, two samples
  late);
- initial poses drawn per draw (offset up to 1 m from the reference's start
  in any direction, any heading), and the paper's start poses as their own
  condition (``mismatch-paper-pose``) on the paper's two paths.

The held-out set also holds ``MISSIONS``: a lawnmower survey with
line-arc U-turns, a rounded square (90 degree turns), a waypoint route
with line-arc corners and station keeping after a 2 m approach, each
labelled feasible or not (`bsrtrack.trajectories.check_feasible`) and
shaped as every run shapes an infeasible path (`bsrtrack.shaping`, the same
for every controller), over ``MISSION_DURATION``.

Draw ``i`` of a cell uses seed ``i`` and the same plant factors, pose and
current direction for every controller.  A run *loses the path* when its
status is not ``tracking`` (`bsrtrack.status.is_lost`): e_d above
``LOST`` (0.15 m, ``simulation.lost_distance``) at any control instant of
the final window, or diverged or failed.  Reported per cell: median, p95,
p99, max of the final-window mean e_d, fraction lost, fraction diverged,
and the whole run: the settle time (e_d within 5 cm for 10 s), the
largest e_d and its p95 after settling, the integral of e_d and the
fraction of the run off the path (``WHOLE_RUN``).
Compiled controllers run as batches (in this process, or as Dask tasks on a
given scheduler); the compiled NMPC (``solver = "rti"``) runs every cell on
``nmpc_draws`` draws; a CasADi NMPC runs draw by draw in worker processes,
only on ``NMPC_CELLS``.
"""

import dataclasses
import math
import time
from pathlib import Path

import numpy as np

from ..batch import simulate_batch
from ..controller import ADRCConfig, ADRCPlusConfig, ChannelGains
from ..errors import ConfigError
from ..io import (
    atomic_savefig,
    atomic_write_json,
    atomic_write_text,
    provenance,
    read_json,
    results_dir,
)
from ..model import BSRParams
from ..scenario import load_scenario
from ..status import finished, is_lost
from ..trajectories import (
    Circle,
    FigureEight,
    Lawnmower,
    RoundedPolygon,
    Route,
    Sinusoid,
    StationKeeping,
    Straight,
    Waypoints,
    check_feasible,
)

LOST = 0.15  # [m] simulation.lost_distance: e_d above it in the final window is lost
#: Whole-run metrics kept per draw (see `bsrtrack.kernels.metrics`).
WHOLE_RUN = ("settle_time", "ed_p95_settled", "ed_max_settled", "iae", "off_path_fraction")
PLANT_FIELDS = ("m11", "m22", "m33", "d11", "d22", "d33")
DURATION, WINDOW = 150.0, 30.0


def _random_waypoints(seed, n=5, step=1.5):
    """Waypoints of a random walk with turns of at most 60 degrees (a smooth spline)."""
    rng = np.random.default_rng(seed)
    pts, heading = [np.zeros(2)], rng.uniform(-math.pi, math.pi)
    for _ in range(n - 1):
        heading += rng.uniform(-math.pi / 3, math.pi / 3)
        pts.append(pts[-1] + step * np.array([math.cos(heading), math.sin(heading)]))
    return tuple(map(tuple, np.round(pts, 3).tolist()))


#: The paper's paths and what the controllers were designed and tuned on.
DESIGN = {
    "straight": Straight(),
    "circle": Circle(radius=1.0, omega=0.1),
    "circle-0.5": Circle(radius=0.5, omega=0.2),
    "figure-eight-1.5": FigureEight(size=1.5, omega=0.05),
    "sinusoid-0.3": Sinusoid(amplitude=0.3, wavelength=4.0, speed=0.1),
}
#: Smooth paths nobody tuned on: the headline set.
HELD_OUT = {
    "figure-eight-1.0": FigureEight(size=1.0, omega=0.05),
    "figure-eight-2.5": FigureEight(size=2.5, omega=0.04),
    "sinusoid-0.5": Sinusoid(amplitude=0.5, wavelength=6.0, speed=0.1),
    "sinusoid-0.2-fast": Sinusoid(amplitude=0.2, wavelength=5.0, speed=0.12),
    "spline-a": Waypoints(points=_random_waypoints(101), speed=0.1, accel=0.01),
    "spline-b": Waypoints(points=_random_waypoints(202), speed=0.08, accel=0.01),
}
#: Missions nobody tuned on (held out): line-arc corners, surveys, holds.
MISSIONS = {
    "lawnmower": Lawnmower(origin=(0.0, 0.0), width=4.0, height=2.0, spacing=1.0,
                           turn_radius=0.4, speed=0.1, accel=0.01),
    "rounded-square": RoundedPolygon(vertices=((0.0, 0.0), (3.0, 0.0), (3.0, 3.0), (0.0, 3.0)),
                                     radius=(0.5,), laps=1, speed=0.1, accel=0.01),
    "waypoint-route": Route(points=((0.0, 0.0), (3.0, 0.0), (4.5, 2.0), (2.0, 3.5), (0.0, 2.5)),
                            radius=(0.6, 0.5, 0.6), speed=0.1, accel=0.01),
    "station-keeping": StationKeeping(points=((-2.0, 0.0), (0.0, 0.0)), dwell=(0.0, 240.0),
                                      speed=0.1, accel=0.01),
}
MISSION_DURATION = 240.0  # [s] long enough for the shaped missions to end and hold
CONDITIONS = ("nominal", "mismatch", "current", "camera", "mismatch-paper-pose")
PAPER_POSE_PATHS = ("straight", "circle")  # where the paper gives start poses

#: Cells the NMPC runs (path, condition, share of ``nmpc_draws``): the targets'
#: cells get all of them, the held-out headline cells 30% (time budget).
NMPC_CELLS = tuple((p, "mismatch", 1.0) for p in ("straight", "circle")) + tuple(
    (p, c, 0.3) for p in ("figure-eight-1.0", "sinusoid-0.5", "spline-a")
    for c in ("nominal", "mismatch"))


def controllers(tuned=True, nmpc=False, presets=None):
    """The compared controllers (name -> config).

    ``tuned``: the ``tuned-<name>`` presets of the equal-budget search
    (`bsrtrack.experiments.equal_budget`) where they ship, or where ``presets``
    (a folder of ``tuned-<name>.toml``) has them; else the hand-set values
    (the paper's framework in its LOS reading, ADRC+, the baselines' and the
    NMPC's defaults).  ``nmpc``: include the NMPC.
    """
    from ..baselines import PIDConfig, SMCConfig
    yaw = ChannelGains(r0=3.490658503988659, h0=0.5, kp=0.09, kd=0.6, wo=1.2, b0=0.25)
    xy = ChannelGains(b0=0.24)
    out = {
        "adrc": ADRCConfig(x=xy, y=xy, yaw=yaw, yaw_reference="los", los_gain=0.15),
        "adrc-plus": ADRCPlusConfig(),
        "pid": PIDConfig(),
        "smc": SMCConfig(),
    }
    if nmpc:
        from ..nmpc import NMPCConfig
        out["nmpc"] = NMPCConfig()
    if tuned:
        from ..scenario import list_scenarios, load_scenario
        names = set(list_scenarios())
        for name in out:
            local = Path(presets) / f"tuned-{name}.toml" if presets else None
            if local is not None and local.is_file():
                out[name] = load_scenario(str(local)).controller
            elif f"tuned-{name}" in names:
                out[name] = load_scenario(f"tuned-{name}").controller
    return out


def duration_of(path):
    """Run length of a path's cells [s]."""
    return MISSION_DURATION if path in MISSIONS else DURATION


def check_paths(paths, duration=DURATION):
    """Refuse (ConfigError naming the path and the limit) any infeasible smooth path
    (missions are labelled instead: `feasibility`)."""
    sc = load_scenario("adrc-plus-straight")
    for name, traj in paths.items():
        if name in MISSIONS:
            continue
        ok, msg = check_feasible(traj, duration, sc.plant, sc.thrusters)
        if not ok:
            raise ConfigError(f"path {name!r}: {msg}")


def feasibility(paths):
    """Per mission: its feasibility label (``check_feasible`` over the run) and what
    shaping did to it (`bsrtrack.shaping.ShapingReport.as_dict`)."""
    from ..simulation import planned_trajectory
    out = {}
    for name in paths:
        if name not in MISSIONS:
            continue
        sc = base_scenario(name, paths[name], "nominal", ADRCPlusConfig())
        ok, msg = check_feasible(paths[name], sc.simulation.duration, sc.plant, sc.thrusters)
        out[name] = {"feasible": bool(ok), "message": msg,
                     "shaping": planned_trajectory(sc)[1].as_dict()}
    return out


DRAW_SEED = 12345  # the protocol's draws; tuning draws its own runs (experiments.equal_budget)


def draws(n, seed=DRAW_SEED, lo=0.5, hi=1.5):
    """Per-draw plant factors, pose offsets and current directions.

    Each quantity has its own random stream (children of ``seed``), drawn
    draw by draw, so the first ``m`` draws of ``draws(n)`` are ``draws(m)``.
    """
    rng = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(5)]
    return {
        "factors": rng[0].uniform(lo, hi, (n, len(PLANT_FIELDS))),
        "offset": rng[1].uniform(0.0, 1.0, n),  # [m]
        "bearing": rng[2].uniform(-math.pi, math.pi, n),
        "heading": rng[3].uniform(-math.pi, math.pi, n),  # relative to the path heading
        "current_dir": rng[4].uniform(-math.pi, math.pi, n),
    }


def base_scenario(path, traj, condition, controller):
    """The scenario of one cell (before per-draw overrides)."""
    name = "adrc-plus-circle" if path.startswith("circle") else "adrc-plus-straight"
    sets = [f"simulation.duration={duration_of(path)}", f"simulation.steady_window={WINDOW}"]
    if condition == "camera":
        sets += ["camera.noise=[0.003, 0.003, 0.005]", "camera.latency=2"]
    sc = load_scenario(name, sets)
    return dataclasses.replace(sc, trajectory=traj, controller=controller, model=BSRParams(),
                               name=f"{path}/{condition}")


def cell_overrides(sc, path, condition, d, idx):
    """Per-draw overrides of a cell for draws ``idx``."""
    nominal = BSRParams()
    over = {}
    if condition.startswith("mismatch"):
        for j, f in enumerate(PLANT_FIELDS):
            over[f"plant.{f}"] = getattr(nominal, f) * d["factors"][idx, j]
    if condition == "current":
        over["disturbance.current.velocity"] = CURRENT_SPEED * np.c_[np.cos(d["current_dir"][idx]),
                                                            np.sin(d["current_dir"][idx])]
    if condition != "mismatch-paper-pose":
        row = sc.trajectory.table(np.array([0.0]))[0]
        off, b = d["offset"][idx], d["bearing"][idx]
        over["initial.pose"] = np.c_[row[0] + off * np.cos(b), row[1] + off * np.sin(b),
                                     row[6] + d["heading"][idx]]
    return over


CURRENT_SPEED = 0.03  # [m/s] the current condition's current


def current_feasible(paths, d, n):
    """Per path, which of draws ``0 .. n-1`` the current condition leaves feasible.

    In draw ``i``'s current (``CURRENT_SPEED`` towards ``d["current_dir"][i]``)
    the robot must point along the path's course through the water, which
    turns fast where the path's velocity nearly cancels the current;
    `check_feasible` with that current says whether it stays within the yaw
    limits (for a mission: of the shaped path it is flown on).  Returns
    ``{path: bool array of n}``.
    """
    from ..shaping import shape
    sc = load_scenario("adrc-plus-straight")
    cur = CURRENT_SPEED * np.c_[np.cos(d["current_dir"][:n]), np.sin(d["current_dir"][:n])]
    # A mission is judged as it is flown: shaped (in still water, as every run shapes it).
    flown = {name: shape(traj, duration_of(name), sc.plant, sc.thrusters)[0]
             if name in MISSIONS else traj for name, traj in paths.items()}
    return {name: np.array([check_feasible(traj, duration_of(name), sc.plant, sc.thrusters,
                                           current=(float(cx), float(cy)))[0]
                            for cx, cy in cur])
            for name, traj in flown.items()}


def current_split(results, feasible):
    """Per current cell, the fraction of draws the current makes infeasible and the
    fraction lost among the feasible and among the infeasible draws."""
    out = {}
    for (c, p, cond), (ed, ok, whole) in results.items():
        if cond != "current" or p not in feasible:
            continue
        f = feasible[p][:len(ed)]
        lost = np.asarray(whole["lost"], dtype=bool)
        out[f"{c}|{p}"] = {"n": int(len(ed)), "infeasible": float((~f).mean()),
                           "lost_feasible": float(lost[f].mean()) if f.any() else float("nan"),
                           "lost_infeasible": float(lost[~f].mean()) if (~f).any()
                           else float("nan"),
                           "max_feasible": float(np.max(np.asarray(ed, float)[f & ok]))
                           if (f & ok).any() else float("nan")}
    return out


def completed(status):
    """Runs that ended normally (status "tracking" or "lost"), not diverged or failed."""
    return finished(status)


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


def cells(paths):
    for p in paths:
        if p in DESIGN and p in MISSIONS:  # pragma: no cover - the sets are disjoint
            raise ConfigError(f"{p!r} is both a design path and a mission")
        for c in CONDITIONS:
            if c == "mismatch-paper-pose" and p not in PAPER_POSE_PATHS:
                continue
            yield p, c


def _whole(metrics, status):
    """The per-draw arrays a cell keeps besides e_d: lost (`is_lost`) and ``WHOLE_RUN``."""
    return {"lost": is_lost(status),
            **{k: np.asarray(metrics[k], dtype=float) for k in WHOLE_RUN}}


def _cell(cfg, p, traj, c, n, d):
    """One cell's batch: ``(ed, ok, whole, failed_solves, seconds)`` of draws ``0 .. n-1``
    (``failed_solves`` per draw: the NMPC's failed solves, NaN where the controller
    counts none, or None)."""
    idx = np.arange(n)
    t0 = time.perf_counter()
    sc = base_scenario(p, traj, c, cfg)
    b = simulate_batch(sc, idx, cell_overrides(sc, p, c, d, idx), progress=False)
    failed = b.metrics.get("nmpc_failed_solves")
    failed = np.asarray(failed, dtype=float) if failed is not None else None
    return (b.metrics["ed_ss"], completed(b.status), _whole(b.metrics, b.status), failed,
            time.perf_counter() - t0)


def run_compiled(paths, n, d, progress=None, presets=None, nmpc_n=0, scheduler=None,
                 failures=None):
    """Every compiled controller on every cell; returns ``({(ctrl, path, cond): (ed, ok,
    whole)},
    {ctrl: {"seconds", "runs", "failed_solves"}})``.

    ``nmpc_n`` > 0 adds the NMPC when its configuration is compiled (``solver =
    "rti"``), on ``nmpc_n`` draws per cell.  ``scheduler``: run the cells as tasks
    on that Dask scheduler instead of one after the other in this process.
    ``failures``: a dict that receives, per cell whose controller counts failed
    solves (the NMPC), the failed solves of each draw.
    """
    ctrls = {k: v for k, v in controllers(nmpc=nmpc_n > 0, presets=presets).items()
             if v.compiled}
    jobs = [(cname, p, c, nmpc_n if cname == "nmpc" else n)
            for cname in ctrls for p, c in cells(paths)]
    jobs = [j for j in jobs if j[3] > 0]
    args = [(ctrls[cname], p, paths[p], c, m, d) for cname, p, c, m in jobs]
    if scheduler:
        from .cluster import open_client
        with open_client(scheduler, quiet=True) as client:
            futs = [client.submit(_cell, *a, pure=False) for a in args]
            outs = client.gather(futs)
    else:
        outs = []
        for j, a in enumerate(args):
            outs.append(_cell(*a))
            last = j + 1 == len(jobs) or jobs[j + 1][0] != jobs[j][0]
            if progress and last:
                done = [o for (cn, *_), o in zip(jobs, outs, strict=False) if cn == jobs[j][0]]
                progress(f"  {jobs[j][0]}: {jobs[j][3]} draws x {len(done)} cells "
                         f"({sum(o[4] for o in done):.0f} s)")
    out, cost = {}, {}
    for (cname, p, c, m), (ed, ok, whole, failed, sec) in zip(jobs, outs, strict=True):
        out[(cname, p, c)] = (ed, ok, whole)
        k = cost.setdefault(cname, {"seconds": 0.0, "runs": 0, "failed_solves": 0})
        k["seconds"] += sec
        k["runs"] += m
        if failed is not None:
            k["failed_solves"] += int(np.nansum(failed))
            if failures is not None and np.isfinite(failed).any():
                failures[(cname, p, c)] = failed
    return out, cost


def run_in_processes(fn, jobs, workers=2, progress=None, label=""):
    """``[fn(job) for job in jobs]`` on ``workers`` forked processes tied to this
    one, in order, with a progress line every tenth of the jobs."""
    from .._procs import process_pool
    t0 = time.perf_counter()
    with process_pool(workers) as pool:
        outs = []
        for j, o in enumerate(pool.map(fn, jobs, chunksize=1), 1):
            outs.append(o)
            if progress and (j % max(len(jobs) // 10, 1) == 0 or j == len(jobs)):
                progress(f"  {label}{j}/{len(jobs)} ({time.perf_counter() - t0:.0f} s)")
    return outs


def _nmpc_job(args):
    from ..simulation import simulate
    sc, seed = args
    res = simulate(sc, seed=seed, record_every=0)
    m = res.metrics
    return (m["ed_ss"] if m["ed_ss"] is not None else float("nan"), bool(completed(res.status)),
            m.get("solve_time_p50", np.nan), m.get("solve_time_p95", np.nan),
            m.get("solve_time_max", np.nan), m.get("nmpc_failed_solves", 0), m.get("solves", 0),
            bool(is_lost(res.status)),
            *(np.nan if m[k] is None else m[k] for k in WHOLE_RUN))


def run_nmpc(paths, n, d, config=None, workers=2, progress=None, cells=None):
    """The NMPC on ``cells`` (default ``NMPC_CELLS``; those whose path is in ``paths``)."""
    from ..nmpc import NMPCConfig, require_casadi
    from ..scenario import ScenarioEditor
    cfg = config or NMPCConfig()
    if not cfg.compiled:
        require_casadi()
    jobs, keys = [], []
    for p, c, share in cells or NMPC_CELLS:
        if p not in paths:
            continue
        m = max(int(round(share * n)), 1)
        sc = base_scenario(p, paths[p], c, cfg)
        over = cell_overrides(sc, p, c, d, np.arange(m))
        editor = ScenarioEditor(sc, over)
        for i in range(m):
            jobs.append((editor.with_values({k: v[i] for k, v in over.items()}), i))
        keys.append((p, c, len(jobs) - m, len(jobs)))
    res = run_in_processes(_nmpc_job, jobs, workers, progress, "nmpc: ")
    out = {}
    for p, c, lo, hi in keys:
        chunk = np.array(res[lo:hi], dtype=float)
        whole = {"lost": chunk[:, 7].astype(bool),
                 **{k: chunk[:, 8 + j] for j, k in enumerate(WHOLE_RUN)}}
        out[("nmpc", p, c)] = (chunk[:, 0], chunk[:, 1].astype(bool), chunk[:, 2:7], whole)
    return out


def solve_stats(st):
    """Solve times of NMPC runs (`run_nmpc`'s per-run rows): the median over runs of
    each run's p50 and p95 and the largest [ms] (NaN where the runs did not time
    their solves: the compiled NMPC), failed solves and solves."""
    def ms(fn, col):
        v = st[:, col][np.isfinite(st[:, col])]
        return float(fn(v) * 1e3) if v.size else float("nan")
    return {"p50_ms": ms(np.median, 0), "p95_ms": ms(np.median, 1), "max_ms": ms(np.max, 2),
            "failures": int(st[:, 3].sum()), "solves": int(st[:, 4].sum())}


RUNS_FILE = "runs.parquet"


def runs_table(results, failures=None):
    """One row per run of ``results`` (`evaluate`'s cells): a `pyarrow.Table`.

    Columns: ``controller``, ``path``, ``set`` (``design``, ``held-out`` or
    ``missions``), ``condition``, ``draw`` and ``seed`` (draw ``i`` runs on seed
    ``i``), ``ed_ss`` [m] (final-window mean e_d; NaN where the run diverged),
    ``completed`` (`completed`), ``outcome`` (``tracking``; ``lost``: `is_lost`;
    ``diverged``: did not complete), the whole-run metrics of ``WHOLE_RUN``
    (``settle_time`` [s], ``ed_p95_settled`` and ``ed_max_settled`` [m], ``iae``
    [m s], ``off_path_fraction``) and ``failed_solves`` (the NMPC's failed
    solves in the run; null for controllers that have none).
    """
    import pyarrow as pa
    names = ("controller", "path", "set", "condition", "draw", "seed", "ed_ss", "completed",
             "outcome", *WHOLE_RUN, "failed_solves")
    cols = {k: [] for k in names}
    sets = {**dict.fromkeys(DESIGN, "design"), **dict.fromkeys(HELD_OUT, "held-out"),
            **dict.fromkeys(MISSIONS, "missions")}
    for key, (ed, ok, whole) in results.items():
        cname, p, c = key
        ed, ok = np.asarray(ed, dtype=float), np.asarray(ok, dtype=bool)
        lost = np.asarray(whole["lost"], dtype=bool)
        n = len(ed)
        failed = (failures or {}).get(key)
        cols["controller"] += [cname] * n
        cols["path"] += [p] * n
        cols["set"] += [sets.get(p, "held-out")] * n
        cols["condition"] += [c] * n
        cols["draw"] += list(range(n))
        cols["seed"] += list(range(n))
        cols["ed_ss"] += ed.tolist()
        cols["completed"] += ok.tolist()
        cols["outcome"] += np.where(~ok, "diverged", np.where(lost, "lost", "tracking")).tolist()
        for w in WHOLE_RUN:
            cols[w] += np.asarray(whole[w], dtype=float).tolist()
        cols["failed_solves"] += [None] * n if failed is None else \
            [int(v) if np.isfinite(v) else None for v in np.asarray(failed, dtype=float)]
    types = {"draw": pa.int64(), "seed": pa.int64(), "ed_ss": pa.float64(),
             "completed": pa.bool_(), "failed_solves": pa.int64(),
             **dict.fromkeys(WHOLE_RUN, pa.float64())}
    units = "ed_ss, ed_p95_settled, ed_max_settled: m; settle_time: s; iae: m s"
    return pa.table({k: pa.array(v, type=types.get(k, pa.string())) for k, v in cols.items()},
                    metadata={"bsrtrack.units": units, "bsrtrack.lost_threshold_m": str(LOST)})


def _failures_of(folder):
    """Per cell, the failed solves per draw in ``folder``'s runs table (none: {})."""
    import pyarrow.parquet as pq
    path = Path(folder) / RUNS_FILE
    if not path.is_file():
        return {}
    t = pq.read_table(path, columns=["controller", "path", "condition", "failed_solves"])
    out = {}
    for row in t.to_pylist():
        v = row["failed_solves"]
        out.setdefault((row["controller"], row["path"], row["condition"]), []).append(
            np.nan if v is None else v)
    return {k: np.asarray(v, dtype=float) for k, v in out.items()
            if np.isfinite(np.asarray(v, dtype=float)).any()}


def write_run(out, summary, results, paths, overwrite=False, folder=None, failures=None):
    """protocol.json, provenance.json, runs.parquet (`runs_table`), draws.npz, PROTOCOL.md
    and the ECDF figures, staged and moved into ``out`` (or written into ``folder``
    as they are)."""
    from ..io import atomic_write_parquet

    def write(dest):
        atomic_write_json(dest / "protocol.json", summary)
        atomic_write_parquet(dest / RUNS_FILE, runs_table(results, failures))
        atomic_write_json(dest / "provenance.json",
                          provenance("protocol", "completed", draws=summary["draws"],
                                     nmpc_draws=summary["nmpc_draws"]))
        np.savez_compressed(dest / "draws.npz",
                            **{"|".join(k): np.asarray(v[0], dtype=float) for k, v in results.items()},
                            **{"ok|" + "|".join(k): np.asarray(v[1], dtype=bool)
                               for k, v in results.items()},
                            **{f"{w}|" + "|".join(k): np.asarray(v[2][w])
                               for k, v in results.items() for w in ("lost", *WHOLE_RUN)})
        atomic_write_text(dest / "PROTOCOL.md", render(summary))
        _ecdf(dest, results, paths)
    if folder is not None:
        write(folder)
        return
    with results_dir(out, label="protocol", overwrite=overwrite) as staging:
        write(staging)


def merge(out, other, progress=print):
    """Add the cells of the protocol run in folder ``other`` (for instance the NMPC,
    run separately on the same draws) to the run in ``out``; rewrites its files."""
    from pathlib import Path
    out, other = Path(out), Path(other)
    for folder in (out, other):
        if not (folder / "protocol.json").is_file():
            raise ConfigError(f"{folder} holds no protocol run (no protocol.json)")
    summary = read_json(out / "protocol.json")
    extra = read_json(other / "protocol.json")
    if extra.get("draw_seed", DRAW_SEED) != summary.get("draw_seed", DRAW_SEED):
        raise ConfigError(f"{other} used draw seed {extra.get('draw_seed', DRAW_SEED)}, {out} "
                          f"{summary.get('draw_seed', DRAW_SEED)}: cells of different draw sets "
                          "cannot be merged")
    if extra["draws"] != summary["draws"]:
        raise ConfigError(f"{other} used {extra['draws']} draws, {out} {summary['draws']}: "
                          "cells of different draw sets cannot be merged")
    results, failures = {}, {**_failures_of(out), **_failures_of(other)}
    for folder in (out, other):
        with np.load(folder / "draws.npz") as z:
            for k in z.files:
                if k.count("|") == 2:
                    results[tuple(k.split("|"))] = (z[k], z["ok|" + k], {
                        w: z[f"{w}|{k}"] for w in ("lost", *WHOLE_RUN)})
    summary["missions"] = [p for p in MISSIONS
                           if p in summary.get("missions", []) + extra.get("missions", [])]
    summary.setdefault("feasibility", {}).update(extra.get("feasibility", {}))
    paths = {p: t for p, t in {**DESIGN, **HELD_OUT, **MISSIONS}.items()
             if p in summary["design"] + summary["held_out"] + summary["missions"]}
    summary["cells"] = {"|".join(k): distribution(v[0], v[1], v[2]["lost"], v[2])
                        for k, v in results.items()}
    summary["pooled"] = pool(results, paths)
    summary["current_split"] = current_split(
        results, current_feasible(paths, draws(summary["draws"], summary.get(
            "draw_seed", DRAW_SEED)), summary["draws"]))
    summary["nmpc_solve"].update(extra["nmpc_solve"])
    summary.setdefault("cost", {}).update(extra.get("cost", {}))
    summary["nmpc_draws"] = max(summary["nmpc_draws"], extra["nmpc_draws"])
    summary["elapsed_s"] += extra["elapsed_s"]
    summary["merged_from"] = str(other)
    write_run(out, summary, results, paths, folder=out, failures=failures)
    if progress:
        progress(f"merged {other} into {out}")
    return summary


def evaluate(out, draws_n=1000, nmpc_draws=100, nmpc=True, paths="all", overwrite=False,
             progress=print, workers=2, compiled=True, presets=None, scheduler=None,
             draw_seed=DRAW_SEED):
    """Run the protocol; writes protocol.json, PROTOCOL.md, draws.npz and ECDF figures.

    ``paths``: "all", "design", "held-out" (the smooth held-out paths and the
    missions) or "missions".  ``compiled=False`` runs the
    NMPC only (to `merge` into a run of the compiled controllers).  ``presets``:
    a folder of ``tuned-<name>.toml`` to compare instead of the shipped presets.
    The compiled NMPC (``solver = "rti"``) runs every cell on ``nmpc_draws``
    draws; a CasADi NMPC runs draw by draw in ``workers`` processes on
    ``NMPC_CELLS`` only.  ``scheduler``: the compiled cells run on that Dask
    scheduler.
    """
    t_start = time.perf_counter()
    paths = {"all": {**DESIGN, **HELD_OUT, **MISSIONS}, "design": dict(DESIGN),
             "held-out": {**HELD_OUT, **MISSIONS}, "missions": dict(MISSIONS)}[paths]
    check_paths(paths)
    d = draws(draws_n, seed=draw_seed)
    nmpc_n = min(nmpc_draws, draws_n) if nmpc else 0
    nmpc_cfg = controllers(nmpc=True, presets=presets)["nmpc"] if nmpc_n else None
    failures = {}
    results, cost = run_compiled(paths, draws_n if compiled else 0, d, progress, presets,
                                 nmpc_n if nmpc_cfg is not None and nmpc_cfg.compiled else 0,
                                 scheduler, failures)
    results = {k: v for k, v in results.items() if compiled or k[0] == "nmpc"}
    t_compiled = time.perf_counter() - t_start
    solve = {}
    if nmpc_cfg is not None and not nmpc_cfg.compiled:
        nres = run_nmpc(paths, nmpc_n, d, nmpc_cfg, workers=workers, progress=progress)
        for key, (ed, ok, st, whole) in nres.items():
            results[key] = (ed, ok, whole)
            solve[key] = solve_stats(st)
            failures[key] = st[:, 3]
    elapsed = time.perf_counter() - t_start
    table = {"|".join(k): distribution(v[0], v[1], v[2]["lost"], v[2]) for k, v in results.items()}
    pooled = pool(results, paths)
    split = current_split(results, current_feasible(paths, d, draws_n))
    summary = {"draws": draws_n, "draw_seed": draw_seed, "nmpc_draws": nmpc_n,
               "lost_threshold_m": LOST,
               "duration_s": DURATION, "window_s": WINDOW, "elapsed_s": elapsed,
               "compiled_s": t_compiled, "design": list(DESIGN), "held_out": list(HELD_OUT),
               "missions": [p for p in MISSIONS if p in paths],
               "mission_duration_s": MISSION_DURATION, "feasibility": feasibility(paths),
               "cells": table, "pooled": pooled, "current_split": split, "cost": cost,
               "nmpc_solve": {"|".join(k): v for k, v in solve.items()}}
    write_run(out, summary, results, paths, overwrite, failures=failures)
    if progress:
        progress(f"wrote {out}/PROTOCOL.md in {elapsed:.0f} s")
    return summary


#: The path sets of the tables, in the order shown.
SETS = (("held-out", HELD_OUT), ("missions", MISSIONS), ("design", DESIGN))


def pool(results, paths):
    """Distributions over all draws of all paths of each set, per controller and condition.

    Only the paths a controller ran count (the NMPC runs a subset), and the
    number of runs pooled is part of each entry.
    """
    out = {}
    for set_name, names in SETS:
        for c in sorted({k[0] for k in results}):
            for cond in CONDITIONS:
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


def _fmt(v):
    return "n/a" if v != v else (f"{1e3 * v:.1f}" if v < 10 else f"{v:.0f} m")


def render(s):
    """PROTOCOL.md: one table per set, e_d distribution per controller and condition."""
    lines = ["# Evaluation protocol", "",
             f"{s['draws']} draws (seed {s.get('draw_seed', DRAW_SEED)}) per cell for the compiled "
             f"controllers, {s['nmpc_draws']} for "
             f"the NMPC; {s['duration_s']:g} s runs ({s.get('mission_duration_s', 0):g} s for "
             f"missions), e_d is the mean over the final {s['window_s']:g} s; lost: status not "
             f"tracking (e_d > {s['lost_threshold_m']} m at any instant of the final window, or "
             f"diverged). Whole run: settle time (e_d within 5 cm for 10 s, from the drawn start "
             f"pose), p95 and max of e_d after settling, integral of e_d. "
             f"Generated in {s['elapsed_s']:.0f} s of wall time (per controller: \"Cost of the "
             f"runs\").", ""]
    pooled = s.get("pooled", {})
    sets = [("held-out", "Held-out paths"), ("missions", "Held-out missions"),
            ("design", "Design paths")]
    for set_name, title in sets:
        keys = sorted({k.split("|")[1] for k in pooled if k.startswith(set_name + "|")})
        if not keys:
            continue
        lines += [f"## {title} pooled: final window median / p99 / max [mm], lost; whole run",
                  "", "| controller | " + " | ".join(CONDITIONS) + " |",
                  "|---|" + "---|" * len(CONDITIONS)]
        for c in keys:
            row, whole = [], []
            for cond in CONDITIONS:
                v = pooled.get(f"{set_name}|{c}|{cond}")
                row.append("" if v is None else f"{_fmt(v['median'])} / {_fmt(v['p99'])} / "
                           f"{_fmt(v['max'])}, {100 * v['lost']:.1f}% (n={v['n']})")
                whole.append("" if v is None else _whole_cell(v))
            lines.append(f"| {c} | " + " | ".join(row) + " |")
            lines.append(f"| {c}, whole run | " + " | ".join(whole) + " |")
        lines += ["", "Whole-run rows: median settle time [s] (p95; never settled), median of the "
                  "p95 and of the largest e_d after settling [mm].", ""]
    lines += _render_feasibility(s.get("feasibility", {}))
    lines += _versus(s, "adrc-plus", "nmpc")
    for set_name, names in (("Held-out paths", s["held_out"]),
                            ("Held-out missions", s.get("missions", [])),
                            ("Design paths", s["design"])):
        if not names:
            continue
        lines += [f"## {set_name}", "",
                  "| path | condition | controller | n | median [mm] | p95 [mm] | p99 [mm] | "
                  "max [mm] | lost | diverged | settle median / p95 [s], never | p95 after "
                  "settle, median [mm] | integral of e_d, median [m s] |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for key, v in s["cells"].items():
            c, p, k = key.split("|")
            if p not in names:
                continue
            lines.append(f"| {p} | {k} | {c} | {v['n']} | {_fmt(v['median'])} | {_fmt(v['p95'])} "
                         f"| {_fmt(v['p99'])} | {_fmt(v['max'])} | {100 * v['lost']:.1f}% | "
                         f"{100 * v['diverged']:.1f}% | {_sec(v.get('settle_median'))} / "
                         f"{_sec(v.get('settle_p95'))}, {_pct(v.get('never_settled', np.nan))} | "
                         f"{_fmt(v.get('p95_settled_median', np.nan))} | "
                         f"{v.get('iae_median', np.nan):.2f} |")
        lines.append("")
    lines += _render_split(s.get("current_split", {}))
    if s.get("cost"):
        lines += ["## Cost of the runs", "",
                  "| controller | runs | wall time [s] | per 150 s run [ms] | failed solves |",
                  "|---|---|---|---|---|"]
        for c, v in s["cost"].items():
            lines.append(f"| {c} | {v['runs']} | {v['seconds']:.0f} | "
                         f"{1e3 * v['seconds'] / max(v['runs'], 1):.1f} | "
                         f"{v['failed_solves'] if c == 'nmpc' else '-'} |")
        lines.append("")
    if s["nmpc_solve"]:
        lines += ["## NMPC solves", "", "| cell | p50 [ms] | p95 [ms] | max [ms] | failed solves |",
                  "|---|---|---|---|---|"]
        for key, v in s["nmpc_solve"].items():
            lines.append(f"| {key} | {v['p50_ms']:.1f} | {v['p95_ms']:.1f} | {v['max_ms']:.1f} | "
                         f"{v['failures']} of {v['solves']} |")
    return "\n".join(lines) + "\n"


def _pct(v):
    return "n/a" if v != v else f"{100 * v:.1f}%"


def _sec(v):
    return "n/a" if v is None or v != v else ("never" if v == np.inf else f"{v:.1f}")


def _whole_cell(v):
    """A pooled cell's whole-run figures: settle median (p95; never), p95 / max after."""
    if "settle_median" not in v:
        return ""
    return (f"{_sec(v['settle_median'])} s ({_sec(v['settle_p95'])}; "
            f"{_pct(v['never_settled'])}), {_fmt(v['p95_settled_median'])} / "
            f"{_fmt(v['max_settled_median'])}")


def _render_feasibility(feas):
    """Lines of the missions' feasibility labels and what shaping did."""
    if not feas:
        return []
    rows = [f"| {p} | {'feasible' if v['feasible'] else 'infeasible'} | "
            f"{', '.join(v['shaping']['steps']) or '-'} | {v['shaping']['time_added_s']:.1f} | "
            f"{1e3 * v['shaping']['max_deviation_m']:.1f} | "
            f"{'yes' if v['shaping']['feasible'] else 'no'} | {v['message'] or '-'} |"
            for p, v in feas.items()]
    return ["## Missions: feasibility and shaping", "",
            "Every controller is given the same shaped reference (`bsrtrack.shaping`, on by "
            "default).", "",
            "| mission | as planned | shaping | time added [s] | max deviation [mm] | "
            "feasible after | why |", "|---|---|---|---|---|---|---|", *rows, ""]


def _render_split(split):
    """Lines of the current cells split by whether the current leaves the path feasible."""
    if not split:
        return []
    rows = [f"| {k.split('|')[1]} | {k.split('|')[0]} | {v['n']} | {_pct(v['infeasible'])} | "
            f"{_pct(v['lost_feasible'])} | {_fmt(v['max_feasible'])} | "
            f"{_pct(v['lost_infeasible'])} |"
            for k, v in sorted(split.items(), key=lambda kv: kv[0].split("|")[::-1])]
    return ["## Where the current makes the path infeasible", "",
            f"In a {100 * CURRENT_SPEED:g} cm/s current a robot pointing along its course must "
            "point along the path's course through the water; where the path's velocity nearly "
            "cancels the current that course turns faster than the yaw limits allow, and "
            "`check_feasible` with the draw's current, over the whole run (starts and stops "
            "included), labels the draw infeasible. A label, not a verdict: such a draw can "
            "still be tracked, late or by planning ahead. Lost runs split by it:", "",
            "| path | controller | n | draws infeasible | lost, feasible draws | "
            "max e_d, feasible draws [mm] | lost, infeasible draws |",
            "|---|---|---|---|---|---|---|", *rows, ""]


def _versus(s, a, b):
    """Lines of the table of controller ``a`` against ``b`` on every held-out and design
    cell both ran: medians, their ratio, p99, max and fraction lost."""
    cells = s["cells"]
    rows = []

    def ratio(x, y):
        return f"{x / y:.2f}" if y > 0 and math.isfinite(x) and math.isfinite(y) else "n/a"
    for set_name in ("held_out", "missions", "design"):
        for p in s.get(set_name, []):
            for cond in CONDITIONS:
                va, vb = cells.get(f"{a}|{p}|{cond}"), cells.get(f"{b}|{p}|{cond}")
                if va is None or vb is None:
                    continue
                sa, sb = va.get("settle_median", np.nan), vb.get("settle_median", np.nan)
                qa, qb = (va.get("p95_settled_median", np.nan),
                          vb.get("p95_settled_median", np.nan))
                rows.append(f"| {set_name.replace('_', '-')} | {p} | {cond} | {_fmt(va['median'])} "
                            f"({va['n']}) | {_fmt(vb['median'])} ({vb['n']}) | "
                            f"{ratio(va['median'], vb['median'])} | "
                            f"{_fmt(va['p99'])} / {_fmt(va['max'])}, {100 * va['lost']:.1f}% | "
                            f"{_fmt(vb['p99'])} / {_fmt(vb['max'])}, {100 * vb['lost']:.1f}% | "
                            f"{_sec(sa)} / {_sec(sb)} ({ratio(sa, sb)}) | "
                            f"{_fmt(qa)} / {_fmt(qb)} ({ratio(qa, qb)}) |")
    if not rows:
        return []
    return [f"## {a} against {b}: medians [mm] (n), ratio, p99 / max [mm] and lost; settle "
            "time and p95 after settling (medians, ratio)", "",
            f"| set | path | condition | {a} median | {b} median | {a} / {b} | {a} p99 / max, "
            f"lost | {b} p99 / max, lost | settle [s] {a} / {b} | p95 after settle [mm] "
            f"{a} / {b} |", "|---|---|---|---|---|---|---|---|---|---|", *rows, ""]


def _ecdf(out, results, paths):
    """ECDFs per controller, one panel per condition, per path set: of the
    final-window e_d (``ecdf-<set>.png``) and of the settle time
    (``ecdf-settle-<set>.png``; a draw that never settled is off the right
    edge, so its curve ends below 1)."""
    from ..plots import _plt
    plt = _plt()
    for set_name, names in SETS:
        names = [p for p in names if p in paths]
        if not names:
            continue

        def final(cell):
            ed = np.asarray(cell[0], dtype=float)
            return np.maximum(np.where(np.isfinite(ed), ed, 1e3), 1e-5)

        def settle(cell):
            st = np.asarray(cell[2]["settle_time"], dtype=float)
            return np.where(np.isfinite(st), st, 1e9)

        def log_axis(ax):
            ax.axvline(LOST, color="k", lw=0.6, ls="--")
            ax.set_xscale("log")
            ax.set_xlim(1e-4, 10)

        _ecdf_figure(plt, out / f"ecdf-{set_name}.png", results, names, final,
                     "final-window e_d [m]", log_axis, "upper left",
                     f"{set_name} paths: ECDF over draws (all paths of the set pooled)")
        _ecdf_figure(plt, out / f"ecdf-settle-{set_name}.png", results, names, settle,
                     "settle time [s] (5 cm for 10 s)",
                     lambda ax: ax.set_xlim(0, MISSION_DURATION), "lower right",
                     f"{set_name}: ECDF of the settle time over draws (paths pooled)")


def _ecdf_figure(plt, dest, results, names, values, xlabel, axis, legend, title):
    """One ECDF figure: per condition a panel, per controller the ECDF of
    ``values(cell)`` pooled over the paths ``names``."""
    fig, axs = plt.subplots(1, len(CONDITIONS) - 1, figsize=(16, 3.8), sharey=True)
    fig.subplots_adjust(left=0.05, right=0.99, top=0.86, bottom=0.14, wspace=0.08)
    for ax, cond in zip(axs, CONDITIONS[:-1], strict=True):
        for c in sorted({k[0] for k in results}):
            vals = [values(results[(c, p, cond)]) for p in names if (c, p, cond) in results]
            if not vals:
                continue
            v = np.sort(np.concatenate(vals))
            ax.step(v, np.arange(1, len(v) + 1) / len(v), where="post",
                    label=f"{c} ({len(v)})", lw=1.0)
        axis(ax)
        ax.set_title(cond)
        ax.set_xlabel(xlabel)
        ax.grid(True, lw=0.3)
    axs[0].set_ylabel("fraction of draws")
    axs[0].legend(fontsize=7, loc=legend)
    fig.suptitle(title)
    atomic_savefig(fig, dest, dpi=80)
    plt.close(fig)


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


def nmpc_ablation(out, n=10, workers=2, progress=print, overwrite=False, variants=None):
    """Each NMPC ingredient's effect under random mismatch on the design straight and
    circle (``n`` draws each, drawn poses); writes NMPC_ABLATION.md and .json."""
    base = controllers(nmpc=True)["nmpc"]
    paths = {p: DESIGN[p] for p in ("straight", "circle")}
    d = draws(n)
    rows = []
    for label, opts in NMPC_ABLATION if variants is None else [NMPC_ABLATION[i] for i in variants]:
        t0 = time.perf_counter()
        cfg = dict(opts)
        for key in ("r_rate", "terminal_weight"):  # scales of the shipped weight
            if f"{key}_scale" in cfg:
                cfg[key] = getattr(base, key) * cfg.pop(f"{key}_scale")
        res = run_nmpc(paths, n, d, dataclasses.replace(base, **cfg), workers,
                       cells=[(p, "mismatch", 1.0) for p in paths])
        row = {"variant": label, "options": opts, "config": cfg}
        for p in paths:
            ed, ok, st, whole = res[("nmpc", p, "mismatch")]
            row[p] = {**distribution(ed, ok, whole["lost"], whole),
                      **{f"solve_{k}": v for k, v in solve_stats(st).items() if k.endswith("ms")},
                      "failures": int(st[:, 3].sum()), "solves": int(st[:, 4].sum())}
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
