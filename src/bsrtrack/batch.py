"""Batches of closed-loop runs: ``simulate_batch(...) -> BatchResult``.

Every run is ``bsrtrack.kernels.loop.run_closed_loop``, the kernel
``simulate`` runs, so run ``i`` of a batch equals ``simulate`` with the same
seed and overrides, bit for bit, whatever the batch size or thread count.
"""

import dataclasses
import math
from contextlib import contextmanager

import numpy as np

from .errors import ConfigError
from .kernels import loop as L
from .kernels import metrics as M
from .kernels.batch import run_batch
from .scenario import Scenario, load_scenario
from .simulation import SimulationResult, reference_for, scenario_vectors

__all__ = ["simulate_batch", "BatchResult", "KEEP"]

#: What a batch keeps: metrics only, every ``decimate``-th trace row, or all rows.
KEEP = ("metrics", "decimated", "full")
_MAX_TRACE_BYTES = 4 << 30
_CHUNK = 512  # runs per kernel call: progress granularity only


def _replace_path(obj, parts, value, path):
    """``dataclasses.replace`` along a dotted path, validating on the way."""
    name = parts[0]
    if not dataclasses.is_dataclass(obj) or name not in {f.name for f in dataclasses.fields(obj)}:
        raise ConfigError(f"unknown override key {path!r}")
    if len(parts) == 1:
        current = getattr(obj, name)
        if isinstance(current, tuple):
            value = tuple(float(v) for v in np.atleast_1d(value))
        elif isinstance(current, bool):
            value = bool(value)
        elif isinstance(current, int):
            value = int(value)
        elif isinstance(current, float):
            value = float(value)
        new = value
    else:
        new = _replace_path(getattr(obj, name), parts[1:], value, path)
    try:
        return dataclasses.replace(obj, **{name: new})
    except ConfigError as exc:
        raise ConfigError(f"override {path}: {exc}") from None


def _per_run_scenarios(scenario, n, overrides):
    if not overrides:
        return None
    cols = {}
    for key, values in overrides.items():
        if (key.startswith(("simulation.", "trajectory.")) and key != "simulation.seed") or (
                key.startswith("controller.") and key.endswith(".type")):
            raise ConfigError(f"override {key!r} cannot vary per run; set it on the scenario")
        values = np.asarray(values)
        if len(values) != n:
            raise ConfigError(f"override {key!r} has {len(values)} values for {n} runs")
        cols[key] = values
    runs = []
    for i in range(n):
        sc = scenario
        for key, values in cols.items():
            sc = _replace_path(sc, key.split("."), values[i], key)
        runs.append(sc)
    return runs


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
    success : ndarray of bool, shape (n,)
        False where a run diverged.
    traces : ndarray, shape (n, n_rec, len(names)), or None
        Kept traces (``keep`` "decimated" or "full").
    record_every : int
        Control periods between kept trace rows (0: none kept).
    """

    names = L.TRACE_NAMES

    def __init__(self, scenario, seeds, metrics, success, traces, record_every, scenarios):
        self.scenario = scenario
        self.seeds = seeds
        self.metrics = metrics
        self.success = success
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
        ok = bool(self.success[i])
        msg = "completed" if ok else f"diverged at t = {met['diverged_t']:.2f} s"
        return SimulationResult(sc, self.traces[i], met, ok, msg)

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
        return pd.DataFrame({"seed": self.seeds, "success": self.success, **self.metrics})

    def __repr__(self):
        ed = self.metrics["ed_ss"]
        return (f"<BatchResult {self.scenario.name!r}: {len(self)} runs, "
                f"{int(self.success.sum())} completed, ed_ss mean {np.nanmean(ed):.4f} m>")


def simulate_batch(scenario, seeds, overrides=None, keep="metrics", *, decimate=10,
                   threads=None, progress=None):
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
    progress : callable, optional
        Called as ``progress(done, total)`` while the batch runs.

    Returns
    -------
    BatchResult
    """
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    if keep not in KEEP:
        raise ConfigError(f"keep must be one of {', '.join(map(repr, KEEP))}, got {keep!r}")
    seeds = np.arange(seeds, dtype=np.int64) if np.ndim(seeds) == 0 else np.asarray(seeds, dtype=np.int64)
    n = len(seeds)
    if n == 0:
        raise ConfigError("a batch needs at least one seed")
    record_every = {"metrics": 0, "decimated": int(decimate), "full": 1}[keep]
    if keep == "decimated" and record_every < 1:
        raise ConfigError(f"decimate must be >= 1, got {decimate!r}")
    steps = scenario.simulation.n_steps
    n_rec = -(-steps // record_every) if record_every else 0
    if n * n_rec * L.N_TRACE * 8 > _MAX_TRACE_BYTES:
        raise ConfigError(
            f"keeping {keep} traces of {n} runs needs {n * n_rec * L.N_TRACE * 8 / 2**30:.1f} GiB; "
            "use keep='metrics' or a larger decimate")

    if not scenario.controller.compiled:
        raise ConfigError(f"simulate_batch needs a compiled controller (adrc, pid, smc), got "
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
    with _threads(threads):
        for lo in range(0, n, _CHUNK):
            hi = min(lo + _CHUNK, n)
            run_batch(x0s[lo:hi], plants[lo:hi], qs[lo:hi], dps[lo:hi], cams[lo:hi], aps[lo:hi],
                      ref, cps[lo:hi], base.sim, seeds[lo:hi], recs[lo:hi], mets[lo:hi],
                      outcomes[lo:hi])
            if progress:
                progress(hi, n)

    oks = outcomes == L.OUTCOME_COMPLETED
    metrics = {name: mets[:, j].copy() for j, name in enumerate(M.METRIC_NAMES)}
    # Same derived metrics as a single run (simulation.metrics_dict).
    metrics["converged"] = oks & (mets[:, M.M_ED_SS_MAX] < scenario.simulation.converged_tol)
    metrics["duration"] = mets[:, M.M_STEPS_DONE] * scenario.simulation.period
    result = BatchResult(scenario, seeds, metrics, oks, recs if n_rec else None, record_every,
                         scenarios)
    result.outcomes = outcomes
    return result
