"""The closed-loop simulator: ``simulate(scenario) -> SimulationResult``."""

import math
from dataclasses import dataclass

import numpy as np

from .errors import ConfigError
from .kernels import loop as L
from .kernels import metrics as M
from .scenario import Scenario

__all__ = ["simulate", "SimulationResult", "SUMMARY_KEYS", "STATUSES", "scenario_vectors",
           "run_status"]

#: The metrics written to summary.json for each scenario.
SUMMARY_KEYS = ("ed_ss", "etheta_ss_mean", "etheta_ss_max", "surge_ss", "v_ref",
                "converged", "saturated_fraction", "duration")

#: What became of a run: finished within ``simulation.lost_distance`` of the
#: reference over the steady window, finished farther, diverged (non-finite
#: or absurd state), or failed (a controller or solver error).
STATUSES = ("tracking", "lost", "diverged", "failed")


def run_status(finished, ed_ss_max, diverged_t, sim, error=None):
    """``(status, message)`` of one run (one of `STATUSES`).

    Parameters
    ----------
    finished : bool
        The loop ran every period (no divergence, no error).
    ed_ss_max : float or None
        Largest e_d over the steady window [m].
    diverged_t : float or None
        When the run diverged [s].
    sim : SimulationConfig
    error : str, optional
        The controller's error message (status ``"failed"``).
    """
    if error is not None:
        return "failed", f"failed: {error}"
    if not finished:
        return "diverged", f"diverged at t = {diverged_t:.2f} s (non-finite or absurd state)"
    tol, window = sim.lost_distance, min(sim.steady_window, sim.duration)
    if ed_ss_max is not None and ed_ss_max <= tol:
        return "tracking", (f"tracking: e_d <= {ed_ss_max:.4g} m over the final {window:g} s "
                            f"(lost_distance {tol:g} m)")
    return "lost", (f"lost: e_d up to {ed_ss_max:.4g} m over the final {window:g} s "
                    f"(lost_distance {tol:g} m)")


def check_memory(scenario, record_every, runs=1, columns=None):
    """Refuse a run whose trace and reference table would not fit in memory.

    Raises ConfigError with the size needed, before anything is allocated.
    """
    import os
    columns = L.N_TRACE if columns is None else columns
    n = scenario.simulation.n_steps
    n_rec = -(-n // record_every) if record_every > 0 else 0
    need = 8 * (runs * n_rec * columns + n * 8)  # trace rows + reference rows (N_REF = 8)
    try:
        avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        avail = 64 << 30
    if need > avail:
        raise ConfigError(
            f"simulation.duration = {scenario.simulation.duration:g} s ({n} control periods"
            f"{f', {runs} runs' if runs > 1 else ''}) needs {need / 2**30:.1f} GiB for its trace "
            f"and reference, {avail / 2**30:.1f} GiB is free: shorten the run or record fewer "
            "rows (record_every, keep='metrics')")
    return need


@dataclass(frozen=True)
class LoopVectors:
    """A scenario flattened into the kernel vectors of ``run_closed_loop``."""

    x0: np.ndarray
    plant: np.ndarray
    thrusters: np.ndarray
    disturbance: np.ndarray
    camera: np.ndarray
    propellers: np.ndarray
    reference: np.ndarray
    controller: np.ndarray
    sim: np.ndarray
    seed: int


def reference_for(scenario):
    """The scenario's reference table at its control instants, shape (n_steps, N_REF)."""
    s = scenario.simulation
    return np.ascontiguousarray(scenario.trajectory.table(np.arange(s.n_steps) * s.period))


def scenario_vectors(scenario, record_every=1, reference=None):
    """Flatten `Scenario` into `LoopVectors` (shared by `simulate` and batches).

    ``reference`` may pass a precomputed `reference_for` table.
    """
    s = scenario.simulation
    n = s.n_steps
    ss_steps = int(round(s.steady_window * s.control_rate))
    sp = np.zeros(L.N_SIM)
    sp[L.SP_H] = s.period
    sp[L.SP_SUBSTEPS] = s.substeps
    sp[L.SP_N_STEPS] = n
    sp[L.SP_SS_START] = max(n - ss_steps, 0)
    sp[L.SP_REC_EVERY] = record_every
    sp[L.SP_SETTLE_TOL] = s.settle_tol
    sp[L.SP_DIV_POS] = 1e3  # [m]: far outside any workspace
    sp[L.SP_DIV_VEL] = 1e2  # [m/s, rad/s]
    ctrl = scenario.controller
    cp = ctrl.as_array(s.period, scenario.nominal_model) if ctrl.compiled else np.zeros(0)
    return LoopVectors(
        x0=scenario.initial.as_array(), plant=scenario.plant.as_array(),
        thrusters=scenario.thrusters.as_array(), disturbance=scenario.disturbance.as_array(),
        camera=scenario.camera.as_array(s.control_rate), propellers=scenario.propellers.as_array(),
        reference=reference_for(scenario) if reference is None else reference,
        controller=cp, sim=sp, seed=s.seed)


def metrics_dict(met, scenario, status):
    """Named metrics from the kernel's metric vector."""
    # Non-finite values (no steady window, no divergence) become None (JSON null).
    out = {name: float(v) if math.isfinite(v) else None for name, v in zip(M.METRIC_NAMES, met, strict=False)}
    out["converged"] = status == "tracking"
    out["duration"] = out["steps_done"] * scenario.simulation.period
    return out


class SimulationResult:
    """Traces and metrics of one closed-loop run.

    Signals are columns of ``trace``, one row per control period, named in
    ``names`` (``bsrtrack.kernels.loop.TRACE_NAMES``): time ``t`` [s], the
    state ``x, y, psi, u, v, r``, the reference ``xr, yr, psi_r, vxr, vyr``
    and yaw reference ``psi_d``, TD outputs ``td_*``, ESO estimates
    ``eso_*``, demanded and applied wrench ``tau_u_dem, tau_r_dem, tau_u,
    tau_r``, commanded propeller forces ``f1..f4`` and those delivered at
    the end of the period ``f1_act..f4_act``, allocator ``scale``,
    disturbance ``tau_d*``, ocean current ``vcx, vcy``, what the camera
    delivered ``x_meas, y_meas, psi_meas`` and the errors ``e_d`` [m] and
    ``e_theta`` [rad].  TD and ESO columns are NaN for controllers other
    than the ADRC.  Access one with ``result["x"]`` or ``result.x``.

    Attributes
    ----------
    scenario : Scenario
    trace : ndarray, shape (n, len(names))
    metrics : dict
    status : {"tracking", "lost", "diverged", "failed"}
        See `STATUSES` and `run_status`.
    message : str
        One line saying what the status means for this run.
    success : bool
        ``status == "tracking"``.
    """

    names = L.TRACE_NAMES

    def __init__(self, scenario, trace, metrics, status, message):
        if status not in STATUSES:
            raise ValueError(f"status must be one of {STATUSES}, got {status!r}")
        self.scenario = scenario
        self.trace = trace
        self.metrics = metrics
        self.status = status
        self.message = message
        self._index = {n: i for i, n in enumerate(self.names)}

    @property
    def success(self):
        """True when the run finished tracking (``status == "tracking"``)."""
        return self.status == "tracking"

    def __getitem__(self, name):
        try:
            return self.trace[:, self._index[name]]
        except KeyError:
            raise KeyError(f"no signal {name!r}; signals: {', '.join(self.names)}") from None

    def __getattr__(self, name):
        if name.startswith("_") or name not in L.TRACE_NAMES:
            raise AttributeError(name)
        return self[name]

    def summary(self):
        """The summary.json entry: status, message and ``SUMMARY_KEYS`` of ``metrics``."""
        return {"status": self.status, "message": self.message,
                **{k: self.metrics[k] for k in SUMMARY_KEYS}}

    def to_pandas(self):
        """The trace as a `pandas.DataFrame` indexed by time (needs pandas)."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("to_pandas() needs pandas: pip install pandas") from None
        return pd.DataFrame(self.trace, columns=self.names).set_index("t")

    def plot(self, ax=None):
        """Trajectory against reference (Figs. 6 and 8); returns the axes."""
        from .plots import plot_trajectory
        return plot_trajectory(self, ax=ax)

    def __repr__(self):
        m = self.metrics
        return (f"<SimulationResult {self.scenario.name!r}: {self.message}; "
                f"ed_ss={m['ed_ss']:.4f} m, surge_ss={m['surge_ss']:.4f} m/s>")


def simulate(scenario, *, seed=None, record_every=1, controller=None, progress=None):
    """Run one closed-loop simulation.

    The camera samples the plant, the controller runs every ``1 /
    control_rate`` s on what the camera delivers, its propeller forces are
    held over the period (zero-order hold) while the propellers respond and
    RK4 integrates the plant in ``substeps`` steps, and the disturbances act.

    Parameters
    ----------
    scenario : Scenario or str
        A scenario, or a name/path for `bsrtrack.load_scenario`.
    seed : int, optional
        Overrides ``scenario.simulation.seed``.
    record_every : int
        Record every n-th control period (0: metrics only).
    controller : object, optional
        Your own controller instead of the scenario's: anything with
        ``reset(pose, reference)`` and ``step(t, pose, reference) -> forces``
        (reference: a row of ``bsrtrack.kernels.reference``).  It runs in a
        loop driven from Python over the same compiled plant, camera,
        propeller and metric kernels.
    progress : callable, optional
        For a loop driven from Python (slow controllers): receives a line at
        every tenth of the run.

    Returns
    -------
    SimulationResult
    """
    if not isinstance(scenario, Scenario):
        from .scenario import load_scenario
        scenario = load_scenario(scenario)
    if isinstance(record_every, bool) or not isinstance(record_every, (int, np.integer)) or (
            record_every < 0):
        raise ConfigError(f"record_every must be an integer >= 0, got {record_every!r}")
    record_every = int(record_every)
    check_memory(scenario, record_every)
    v = scenario_vectors(scenario, record_every)
    n = scenario.simulation.n_steps
    n_rec = -(-n // record_every) if record_every > 0 else 0
    rec = np.empty((n_rec, L.N_TRACE))
    met = np.zeros(M.N_MET)
    if seed is not None:
        from .scenario import MAX_SEED
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not (
                0 <= seed <= MAX_SEED):
            raise ConfigError(f"seed must be an integer from 0 to {MAX_SEED}, got {seed!r}")
    seed = v.seed if seed is None else int(seed)
    if controller is None and scenario.controller.compiled:
        ok = L.run_closed_loop(v.x0, v.plant, v.thrusters, v.disturbance, v.camera, v.propellers,
                               v.reference, v.controller, v.sim, seed, rec, met)
    else:
        if controller is None:
            controller = scenario.controller.make(scenario.thrusters, scenario.simulation.period,
                                                  scenario.nominal_model, scenario.trajectory)
        ok = run_python_loop(v, controller, seed, rec, met, progress)
    status, message = run_status(ok, _finite_or_none(met[M.M_ED_SS_MAX]),
                                 met[M.M_DIVERGED_T], scenario.simulation)
    metrics = metrics_dict(met, scenario, status)
    if getattr(controller, "solve_times", None):
        metrics["solve_time_mean"] = float(np.mean(controller.solve_times))
        metrics["solve_time_max"] = float(np.max(controller.solve_times))
    if hasattr(controller, "failed_solves"):  # solves whose result was not used (NMPC)
        metrics["nmpc_failed_solves"] = int(controller.failed_solves)
    if hasattr(controller, "compute_time"):
        metrics["controller_us_per_step"] = controller.compute_time / max(
            metrics["steps_done"], 1) * 1e6
    if ok:
        rows = rec
    else:
        rows = rec[: int(math.ceil(metrics["steps_done"] / max(record_every, 1)))]
    return SimulationResult(scenario, rows, metrics, status, message)


def _finite_or_none(v):
    return float(v) if math.isfinite(v) else None


def run_python_loop(v, controller, seed, rec, met, progress=None):
    """``run_closed_loop`` with a Python controller: the same kernels, step by step."""
    from .kernels import camera as Kc
    from .kernels import environment as Ke
    from .kernels import metrics as Km
    from .kernels.thrust import F_STATIC
    from .kernels.tracking import N_CTRL_OUT

    sp = v.sim
    h = sp[L.SP_H]
    n_sub, n_steps = int(sp[L.SP_SUBSTEPS]), int(sp[L.SP_N_STEPS])
    ss_start, rec_every = int(sp[L.SP_SS_START]), int(sp[L.SP_REC_EVERY])
    # np.uint64: as a Python int a key >= 2**63 would not fit the int64
    # signature compiled for an earlier, smaller key.
    key_d, key_cam, key_c = (np.uint64(key) for key in L.stream_keys(seed))
    x = v.x0.copy()
    out = np.full(N_CTRL_OUT, np.nan)
    tau_d, pose = np.zeros(3), np.zeros(3)
    cs = np.zeros(Kc.N_CAMERA_STATE)
    cur = np.zeros(Ke.N_CURRENT_STATE)
    fa = np.full(4, v.thrusters[F_STATIC])
    acc = np.zeros(Km.N_ACC)
    Km.metrics_reset(acc)
    met[M.M_DIVERGED_T] = np.nan
    ok, k_done = True, 0
    for k in range(n_steps):
        t = k * h
        r = v.reference[k]
        Kc.camera_measure(v.camera, cs, x, k, key_cam, pose)
        if k == 0:
            controller.reset(tuple(pose), r)
        forces = controller.step(t, tuple(pose), r)
        inner = getattr(controller, "output", None)
        if inner is not None and len(inner) == N_CTRL_OUT:
            out[:] = inner
        out[:4] = forces
        ed, eth = Km.metrics_update(acc, x, v.reference, k, out, t, h, ss_start, sp[L.SP_SETTLE_TOL],
                                    v.thrusters[F_STATIC])
        xs = x.copy()
        vcx, vcy = L.advance_period(x, out, v.plant, v.thrusters, v.disturbance, v.propellers,
                                    cur, fa, key_d, key_c, k, t, h, n_sub, tau_d)
        if rec_every > 0 and k % rec_every == 0:
            L.record_row(rec, k // rec_every, t, xs, v.reference, k, out, tau_d, ed, eth, fa, vcx,
                         vcy, pose)
        k_done = k + 1
        if progress and k_done % max(n_steps // 10, 1) == 0:
            progress(f"  t = {k_done * h:.0f} s of {n_steps * h:.0f} s")
        if L.diverged(x, sp[L.SP_DIV_POS], sp[L.SP_DIV_VEL]):
            ok = False
            met[M.M_DIVERGED_T] = k_done * h
            break
    Km.metrics_finalize(acc, met, k_done, ss_start, h)
    return ok
