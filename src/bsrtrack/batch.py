"""Batches of closed-loop runs: ``simulate_batch(...) -> BatchResult``.

Every run is ``bsrtrack.kernels.loop.run_closed_loop``, the kernel
``simulate`` runs, so run ``i`` of a batch equals ``simulate`` with the same
seed and overrides, bit for bit, whatever the batch size or thread count.
"""

import math
from contextlib import contextmanager

import numpy as np

from .errors import ConfigError
from .kernels import loop as L
from .kernels import metrics as M
from .kernels.batch import run_batch
from .scenario import MAX_SEED, Scenario, ScenarioEditor, load_scenario
from .simulation import (
    SimulationResult,
    check_memory,
    planned_trajectory,
    reference_for,
    run_status,
    scenario_vectors,
)
from .status import RunStatus

__all__ = ["simulate_batch", "BatchResult", "KEEP"]

#: What a batch keeps: metrics only, every ``decimate``-th trace row, or all rows.
KEEP = ("metrics", "decimated", "full")
_MAX_TRACE_BYTES = 4 << 30
_CHUNK = 512  # runs per kernel call: progress granularity only


def _per_run_scenarios(scenario, n, overrides):
    """One scenario per run, each built and checked by `ScenarioEditor` (the TOML path)."""
    if not overrides:
        return None
    if not isinstance(overrides, dict):
        raise ConfigError(f"overrides must be a dict of dotted key -> values, got "
                          f"{type(overrides).__name__}")
    cols = {}
    for key, values in overrides.items():
        if not isinstance(key, str):
            raise ConfigError(f"override key {key!r} must be a dotted name")
        if (key.startswith(("simulation.", "trajectory.")) and key != "simulation.seed") or (
                key.startswith("controller.") and key.endswith(".type")) or key in (
                "simulation", "trajectory", "controller"):
            raise ConfigError(f"override {key!r} cannot vary per run; set it on the scenario")
        if key == "simulation.seed":
            raise ConfigError("override 'simulation.seed' cannot vary per run; pass seeds")
        if isinstance(values, (str, bytes)) or not hasattr(values, "__len__"):
            raise ConfigError(f"override {key!r} needs one value per run (a sequence), "
                              f"got {values!r}")
        if len(values) != n:
            raise ConfigError(f"override {key!r} has {len(values)} values for {n} runs")
        cols[key] = values
    editor = ScenarioEditor(scenario, cols)
    return [editor.with_values({key: values[i] for key, values in cols.items()})
            for i in range(n)]


@contextmanager
def _threads(n):
    import numba
    if n is None:
        yield
        return
    if not 1 <= n <= numba.config.NUMBA_NUM_THREADS:
        raise ConfigError(f"threads must be between 1 and {numba.config.NUMBA_NUM_THREADS}, got {n}")
    old = numba.get_num_threads()
    numba.set_num_threads(n)
    try:
        yield
    finally:
        numba.set_num_threads(old)


class BatchResult:
    """Metrics (and optionally traces) of many runs.

    Attributes
    ----------
    scenario : Scenario
        The base scenario.
    seeds : ndarray of int, shape (n,)
    metrics : dict of str -> ndarray, shape (n,)
        Every metric of ``SimulationResult.metrics``, one value per run
        (NaN where a run had none); ``converged`` is boolean.
    status : ndarray of str, shape (n,)
        Each run's status (``bsrtrack.simulation.STATUSES``).
    message : ndarray of str, shape (n,)
        Each run's one-line message.
    outcomes : ndarray of int, shape (n,)
        The loop's outcome codes (``bsrtrack.kernels.loop.OUTCOME_*``).
    success : ndarray of bool, shape (n,)
        ``status == "tracking"``.
    traces : ndarray, shape (n, n_rec, len(names)), or None
        Kept traces (``keep`` "decimated" or "full").
    record_every : int
        Control periods between kept trace rows (0: none kept).
    shaping : bsrtrack.shaping.ShapingReport
        What reference shaping did to the batch's trajectory (shared by every
        run; also the metrics ``shaping_time_added`` and ``shaping_max_deviation``).
    """

    names = L.TRACE_NAMES

    def __init__(self, scenario, seeds, metrics, status, message, traces, record_every,
                 scenarios, outcomes=None, shaping=None):
        self.scenario = scenario
        self.shaping = shaping
        self.seeds = seeds
        self.metrics = metrics
        self.status = status
        self.message = message
        self.success = status == RunStatus.TRACKING
        self.outcomes = outcomes
        self.traces = traces
        self.record_every = record_every
        self._scenarios = scenarios

    def __len__(self):
        return len(self.seeds)

    def run(self, i):
        """Run ``i`` as a `SimulationResult` (needs kept traces)."""
        if self.traces is None:
            raise ValueError("this batch kept metrics only; use keep='decimated' or 'full'")
        sc = self._scenarios[i] if self._scenarios else self.scenario
        met = {k: (None if isinstance(v[i], float) and math.isnan(v[i]) else v[i].item())
               for k, v in self.metrics.items()}
        outcome = None if self.outcomes is None else L.OUTCOME_NAMES[self.outcomes[i]]
        return SimulationResult(sc, self.traces[i], met, str(self.status[i]), str(self.message[i]),
                                outcome, self.shaping)

    def summary(self):
        """Mean and standard deviation of each metric over the runs."""
        out = {}
        for k, v in self.metrics.items():
            v = np.asarray(v, dtype=float)
            finite = v[~np.isnan(v)]
            out[k] = {"mean": float(finite.mean()) if finite.size else None,
                      "std": float(finite.std()) if finite.size else None}
        return out

    def to_pandas(self):
        """Metrics as a `pandas.DataFrame`, one row per run (needs pandas)."""
        import pandas as pd
        return pd.DataFrame({"seed": self.seeds, "status": self.status, "success": self.success,
                             **self.metrics})

    def __repr__(self):
        ed = self.metrics["ed_ss"]
        return (f"<BatchResult {self.scenario.name!r}: {len(self)} runs, "
                f"{int(self.success.sum())} tracking, ed_ss mean {np.nanmean(ed):.4f} m>")


def simulate_batch(scenario, seeds, overrides=None, keep="metrics", *, decimate=10,
                   threads=None, progress=True):
    """Run many closed loops in compiled code on all cores.

    Parameters
    ----------
    scenario : Scenario or str
        Base scenario (or a name/path for `load_scenario`).
    seeds : int or array_like of int
        Number of runs (seeds ``0 .. n-1``) or the seed of each run.
    overrides : dict of str -> array_like, optional
        Per-run values by dotted key, e.g. ``{"plant.m11": m11s,
        "controller.yaw.kp": kps, "initial.pose": poses}`` (one value, or
        one row for tuples, per run).  Validated like a scenario.  The
        ``simulation`` section cannot vary per run.
    keep : {"metrics", "decimated", "full"}
        Metrics only (computed on the fly, no trace memory), every
        ``decimate``-th trace row, or every row.
    decimate : int
        Trace decimation for ``keep="decimated"``.
    threads : int, optional
        Worker threads (default: numba's, all cores).
    progress : callable or True, optional
        Called as ``progress(done, total)`` in runs while the batch goes (the
        convention of `simulate`).  True (default): a tqdm bar on stderr once
        the batch has run 2 s; None: quiet.

    Returns
    -------
    BatchResult
    """
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    if keep not in KEEP:
        raise ConfigError(f"keep must be one of {', '.join(map(repr, KEEP))}, got {keep!r}")
    seeds = _seeds(seeds)
    n = len(seeds)
    if keep == "decimated" and (isinstance(decimate, bool) or not isinstance(
            decimate, (int, np.integer)) or decimate < 1):
        raise ConfigError(f"decimate must be an integer >= 1, got {decimate!r}")
    record_every = {"metrics": 0, "decimated": int(decimate), "full": 1}[keep]
    steps = scenario.simulation.n_steps
    n_rec = -(-steps // record_every) if record_every else 0
    if n * n_rec * L.N_TRACE * 8 > _MAX_TRACE_BYTES:
        raise ConfigError(
            f"keeping {keep} traces of {n} runs needs {n * n_rec * L.N_TRACE * 8 / 2**30:.1f} GiB; "
            "use keep='metrics' or a larger decimate")
    check_memory(scenario, record_every, n)

    if not scenario.controller.compiled:
        raise ConfigError(f"simulate_batch needs a compiled controller (adrc, adrc-plus, pid, smc, "
                          f"nmpc with solver = 'rti'), got "
                          f"{type(scenario.controller).__name__}; use simulate per seed")
    scenarios = _per_run_scenarios(scenario, n, overrides)
    ref = reference_for(scenario)  # shared: trajectories cannot vary per run
    base = scenario_vectors(scenario, record_every, ref)
    if scenarios is None:
        vecs = [base]
    else:
        vecs = [scenario_vectors(s, record_every, ref) for s in scenarios]

    def stack(field):
        rows = np.array([getattr(v, field) for v in vecs])
        return np.ascontiguousarray(np.broadcast_to(rows, (n, rows.shape[1])) if len(vecs) == 1 else rows)

    x0s, plants, qs = stack("x0"), stack("plant"), stack("thrusters")
    dps, cams, aps = stack("disturbance"), stack("camera"), stack("propellers")
    cps = stack("controller")
    recs = np.full((n, n_rec, L.N_TRACE), np.nan) if n_rec else np.zeros((n, 0, L.N_TRACE))
    mets = np.zeros((n, M.N_MET))
    outcomes = np.zeros(n, dtype=np.int64)  # kernels.loop.OUTCOME_*
    from ._progress import callback
    with _threads(threads), callback(progress, n, scenario.name, unit="run") as report:
        for lo in range(0, n, _CHUNK):
            hi = min(lo + _CHUNK, n)
            run_batch(x0s[lo:hi], plants[lo:hi], qs[lo:hi], dps[lo:hi], cams[lo:hi], aps[lo:hi],
                      ref, cps[lo:hi], base.sim, seeds[lo:hi], recs[lo:hi], mets[lo:hi],
                      outcomes[lo:hi])
            if report:
                report(hi, n)

    metrics = {name: mets[:, j].copy() for j, name in enumerate(M.METRIC_NAMES)}
    # Same status and derived metrics as a single run (simulation.simulate).
    outcome = [run_status(outcomes[i], mets[i], scenario.simulation) for i in range(n)]
    status = np.array([str(o[0]) for o in outcome])
    message = np.array([o[1] for o in outcome], dtype=object)
    metrics["converged"] = status == RunStatus.TRACKING
    metrics["duration"] = mets[:, M.M_STEPS_DONE] * scenario.simulation.period
    shaping = planned_trajectory(scenario)[1]
    metrics["shaping_time_added"] = np.full(n, shaping.time_added)
    metrics["shaping_max_deviation"] = np.full(n, shaping.max_deviation)
    return BatchResult(scenario, seeds, metrics, status, message, recs if n_rec else None,
                       record_every, scenarios, outcomes, shaping)


def _seeds(seeds):
    """Seeds as int64 (``n``: 0 .. n-1), each checked like ``simulation.seed``."""
    if np.ndim(seeds) == 0:
        if isinstance(seeds, bool) or not isinstance(seeds, (int, np.integer)) or seeds < 1:
            raise ConfigError(f"seeds must be a number of runs >= 1 or a list of seeds, "
                              f"got {seeds!r}")
        return np.arange(int(seeds), dtype=np.int64)
    arr = np.asarray(seeds)
    if arr.ndim != 1 or arr.size == 0:
        raise ConfigError(f"seeds must be a 1-d list of at least one seed, got shape {arr.shape}")
    if arr.dtype.kind not in "iu" or arr.min() < 0 or arr.max() > MAX_SEED:
        raise ConfigError(f"seeds must be integers from 0 to {MAX_SEED}, got {seeds!r}"[:200])
    return arr.astype(np.int64)
