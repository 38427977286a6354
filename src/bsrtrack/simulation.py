"""The closed-loop simulator: ``simulate(scenario) -> SimulationResult``."""

import math
from dataclasses import dataclass

import numpy as np

from .errors import ConfigError
from .kernels import loop as L
from .kernels import metrics as M
from .scenario import Scenario
from .status import RunStatus, is_lost  # noqa: F401  (is_lost: public here too)

__all__ = ["simulate", "SimulationResult", "SUMMARY_KEYS", "STATUSES", "scenario_vectors",
           "run_status", "planned_trajectory", "is_lost"]

#: The metrics written to summary.json for each scenario.
SUMMARY_KEYS = ("ed_ss", "etheta_ss_mean", "etheta_ss_max", "surge_ss", "v_ref",
                "converged", "saturated_fraction", "duration", "settle_time",
                "ed_max_settled", "ed_p95_settled", "iae", "off_path_fraction",
                "shaping_time_added", "shaping_max_deviation")

#: What became of a run: finished within ``simulation.lost_distance`` of the
#: reference over the steady window, finished farther, diverged (non-finite
#: or absurd state), or failed (a controller or solver error).
STATUSES = tuple(RunStatus)


def run_status(outcome, met, sim, error=None):
    """``(status, message)`` of one run (one of `STATUSES`) from the loop's outcome code.

    Parameters
    ----------
    outcome : int
        ``bsrtrack.kernels.loop.OUTCOME_*``: completed runs are ``"tracking"``
        or ``"lost"`` by their largest e_d over the steady window against
        ``sim.lost_distance``; non-finite or out-of-bounds runs are
        ``"diverged"``; a controller error is ``"failed"``.
    met : ndarray
        The run's metric vector (``bsrtrack.kernels.metrics``).
    sim : SimulationConfig
    error : str, optional
        What the controller raised.
    """
    t_end = met[M.M_DIVERGED_T]
    if outcome == L.OUTCOME_COMPLETED:
        tol, window = sim.lost_distance, min(sim.steady_window, sim.duration)
        ed = met[M.M_ED_SS_MAX]
        if ed <= tol:
            return RunStatus.TRACKING, (f"tracking: e_d <= {ed:.4g} m over the final {window:g} s "
                                f"(lost_distance {tol:g} m)")
        shown = f"{ed:.4g}"
        if float(shown) <= tol:  # enough digits to show it is beyond lost_distance
            shown = f"{ed:.17g}"
        return RunStatus.LOST, (f"lost: e_d up to {shown} m over the final {window:g} s "
                        f"(lost_distance {tol:g} m)")
    if outcome == L.OUTCOME_NONFINITE:
        return RunStatus.DIVERGED, f"diverged at t = {t_end:.2f} s (non-finite state)"
    if outcome == L.OUTCOME_OUT_OF_BOUNDS:
        return RunStatus.DIVERGED, (f"diverged at t = {t_end:.2f} s (beyond simulation.diverge_distance"
                            f" = {sim.diverge_distance:g} m from the reference or faster than "
                            f"simulation.diverge_speed = {sim.diverge_speed:g} m/s or rad/s)")
    step = int(met[M.M_STEPS_DONE])  # the failing step is the one after the last done
    return RunStatus.FAILED, f"controller failed at step {step}: {error or 'unknown controller type code'}"


#: Peak memory of building the reference table (`reference_for`), per control
#: period [bytes]: the table is 64, its temporaries (and the feasibility check of
#: the shaping step) more; measured with tracemalloc over 2e5 periods, 145
#: (straight) to 334 (waypoints; missions 217-263).  Counting the table alone let
#: a 4e6 s run with record_every=1000 pass the check and be killed for memory at 23 GB.
REFERENCE_BYTES_PER_STEP = 400

#: Memory a run holds beside its trace while the loop runs, per control period
#: [bytes]: the 64-byte reference table, the planned path (a shaped path keeps
#: its clock's nodes) and what the allocator keeps of the table's temporaries.
#: Measured as the peak resident set less the trace (``bench/memory.py``) over
#: 1e6 periods: 64 (CSV) to 131 (a shaped mission); see `check_memory`.
RUN_BYTES_PER_STEP = 120


def check_memory(scenario, record_every, runs=1, columns=None, write_rows=0):
    """Refuse a run whose trace and reference table would not fit in memory.

    The estimate is the larger of building the reference
    (`REFERENCE_BYTES_PER_STEP` a period) and running with it
    (`RUN_BYTES_PER_STEP` a period beside the trace of ``runs`` x recorded
    rows x ``columns`` float64); ``write_rows`` adds the rows of the trace
    that writing it copies out at once (``bsrtrack run``: one Parquet row
    group, `bsrtrack.results.TRACE_ROW_GROUP`).
    Measured against the peak resident set of `simulate` and of
    ``bsrtrack run`` (``bench/memory.py``), a full trace's estimate is
    within 20% from 2e5 periods up, on straight, circular, shaped mission
    and CSV paths; a run that records little is bounded from above.

    Returns
    -------
    int
        The estimate [bytes].

    Raises
    ------
    ConfigError
        With the size needed and what is free, before anything is allocated.
    """
    from ._memory import free_bytes, gib
    columns = L.N_TRACE if columns is None else columns
    n = scenario.simulation.n_steps
    n_rec = -(-n // record_every) if record_every > 0 else 0
    n_ref = n + _preview_rows(scenario)
    need = max(REFERENCE_BYTES_PER_STEP * n_ref,
               8 * runs * n_rec * columns + RUN_BYTES_PER_STEP * n_ref)
    need += 8 * columns * min(n_rec, write_rows)
    avail = free_bytes()
    if need > avail:
        raise ConfigError(
            f"simulation.duration = {scenario.simulation.duration:g} s ({n} control periods"
            f"{f', {runs} runs' if runs > 1 else ''}) needs {gib(need)} for its trace "
            f"and reference, {gib(avail)} is free: shorten the run or record fewer "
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


def planned_trajectory(scenario):
    """The trajectory every controller of ``scenario`` follows, and how it was shaped.

    With ``simulation.shaping`` (the default) an infeasible trajectory is
    shaped by `bsrtrack.shaping.shape` against the yaw limits of the robot the
    controllers assume (``scenario.nominal_model``) over the run and any
    preview; a feasible one, or any with shaping off, is the scenario's own.

    Returns
    -------
    (trajectory, bsrtrack.shaping.ShapingReport)
    """
    from .shaping import ShapingReport, shape
    s = scenario.simulation
    if not s.shaping:
        return scenario.trajectory, ShapingReport(message="shaping off (simulation.shaping)")
    span = (s.n_steps + _preview_rows(scenario)) * s.period
    return shape(scenario.trajectory, span, scenario.nominal_model, scenario.thrusters,
                 s.shaping_margin)


def reference_for(scenario):
    """The scenario's reference table at its control instants, shape (n_steps, N_REF).

    Rows of `planned_trajectory` (the shaped path when the scenario's is
    infeasible).  A controller that predicts (``preview`` [s], the NMPC's
    horizon) gets the rows it reads beyond the run's end too; the loop reads
    only the first ``n_steps``.
    """
    s = scenario.simulation
    n = s.n_steps + _preview_rows(scenario)
    traj = planned_trajectory(scenario)[0]
    return np.ascontiguousarray(traj.table(np.arange(n) * s.period))


def _preview_rows(scenario):
    """Reference rows a predicting controller reads beyond the run's end."""
    return int(math.ceil(getattr(scenario.controller, "preview", 0.0) / scenario.simulation.period))


def scenario_vectors(scenario, record_every=1, reference=None):
    """Flatten `Scenario` into `LoopVectors` (shared by `simulate` and batches).

    ``reference`` may pass a precomputed `reference_for` table.
    """
    s = scenario.simulation
    n = s.n_steps
    ss_steps = int(round(s.steady_window * s.control_rate))
    sp = L.SIM.pack({
        "h": s.period, "substeps": s.substeps, "n_steps": n,
        "ss_start": max(n - ss_steps, 0), "rec_every": record_every,
        "settle_tol": s.settle_tol, "diverge_distance": s.diverge_distance,
        "diverge_speed": s.diverge_speed, "settle_band": s.settle_band,
        "settle_hold": s.settle_hold, "lost_distance": s.lost_distance})
    ctrl = scenario.controller
    cp = ctrl.as_array(s.period, scenario.nominal_model) if ctrl.compiled else np.zeros(0)
    return LoopVectors(
        x0=scenario.initial.as_array(), plant=scenario.plant.as_array(),
        thrusters=scenario.thrusters.as_array(), disturbance=scenario.disturbance.as_array(),
        camera=scenario.camera.as_array(s.control_rate), propellers=scenario.propellers.as_array(),
        reference=reference_for(scenario) if reference is None else reference,
        controller=cp, sim=sp, seed=s.seed)


def metrics_dict(met, scenario, status, shaping=None):
    """Named metrics from the kernel's metric vector (and the shaping's figures)."""
    # Non-finite values (no steady window, no divergence) become None (JSON null).
    out = {name: float(v) if math.isfinite(v) else None
           for name, v in zip(M.METRIC_NAMES, met, strict=False)}
    out["converged"] = status == RunStatus.TRACKING
    out["duration"] = out["steps_done"] * scenario.simulation.period
    shaping = shaping if shaping is not None else planned_trajectory(scenario)[1]
    out["shaping_time_added"] = shaping.time_added
    out["shaping_max_deviation"] = shaping.max_deviation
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
    outcome : str or None
        How the loop ended (``bsrtrack.kernels.loop.OUTCOME_NAMES``).
    shaping : bsrtrack.shaping.ShapingReport
        What reference shaping did (`planned_trajectory`); its time added
        [s] and largest deviation [m] are also the metrics
        ``shaping_time_added`` and ``shaping_max_deviation``.
    """

    names = L.TRACE_NAMES
    #: python-control style views (``TimeResponseData``): ``states``, ``inputs`` and
    #: ``outputs`` are arrays of shape (len(labels), n) in this order.  Inputs: the
    #: wrench the allocator applies and the disturbance; outputs: what the camera delivered.
    state_labels = ("x", "y", "psi", "u", "v", "r")
    input_labels = ("tau_u", "tau_r", "tau_du", "tau_dv", "tau_dr")
    output_labels = ("x_meas", "y_meas", "psi_meas")

    def __init__(self, scenario, trace, metrics, status, message, outcome=None, shaping=None):
        if status not in STATUSES:
            raise ValueError(f"status must be one of {', '.join(STATUSES)}, got {status!r}")
        status = RunStatus(status)
        self.scenario = scenario
        self.shaping = shaping if shaping is not None else planned_trajectory(scenario)[1]
        self.trace = trace
        self.metrics = metrics
        self.status = status
        self.message = message
        self.outcome = outcome
        self._index = {n: i for i, n in enumerate(self.names)}

    @property
    def success(self):
        """True when the run finished tracking (``status == "tracking"``)."""
        return self.status == RunStatus.TRACKING

    def __getitem__(self, name):
        try:
            return self.trace[:, self._index[name]]
        except KeyError:
            raise KeyError(f"no signal {name!r}; signals: {', '.join(self.names)}") from None

    def __getattr__(self, name):
        if name.startswith("_") or name not in L.TRACE_NAMES:
            raise AttributeError(name)
        return self[name]

    @property
    def time(self):
        """Control instants [s], shape (n,) (the ``t`` column)."""
        return self["t"]

    @property
    def states(self):
        """Plant state, shape (6, n), rows ``state_labels``."""
        return np.array([self[n] for n in self.state_labels])

    @property
    def inputs(self):
        """Applied wrench and disturbance, shape (5, n), rows ``input_labels``."""
        return np.array([self[n] for n in self.input_labels])

    @property
    def outputs(self):
        """Camera pose delivered to the controller, shape (3, n), rows ``output_labels``."""
        return np.array([self[n] for n in self.output_labels])

    def to_xarray(self):
        """The trace as an `xarray.Dataset` over ``time``, metrics as attributes (needs xarray)."""
        try:
            import xarray as xr
        except ImportError:
            raise ImportError("to_xarray() needs xarray: pip install xarray") from None
        data = {n: ("time", self[n]) for n in self.names if n != "t"}
        attrs = {"scenario": self.scenario.name, "success": int(self.success),
                 "message": self.message}
        attrs.update({f"metric_{k}": v for k, v in self.metrics.items()
                      if isinstance(v, (int, float)) and not isinstance(v, bool)})
        return xr.Dataset(data, coords={"time": self.time}, attrs=attrs)

    def summary(self):
        """The summary.json entry: status, message and ``SUMMARY_KEYS`` of ``metrics``."""
        return {"status": self.status, "message": self.message,
                **{k: self.metrics[k] for k in SUMMARY_KEYS}, "shaping": self.shaping.message}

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
        ed, surge = m.get("ed_ss"), m.get("surge_ss")
        tail = "" if ed is None or surge is None else (
            f"; ed_ss={ed:.4f} m, surge_ss={surge:.4f} m/s")
        return f"<SimulationResult {self.scenario.name!r}: {self.message}{tail}>"


def simulate(scenario, *, seed=None, record_every=1, controller=None, progress=True):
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
    progress : callable or True, optional
        Called as ``progress(done, total)`` in control periods while the run
        goes (the convention of `simulate_batch`).  True (default): a tqdm bar
        on stderr for a loop driven from Python that lasts over 2 s; None:
        quiet.  A compiled run is one kernel call: a callable hears only its end.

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
    planned, shaping = planned_trajectory(scenario)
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
    error = None
    from ._progress import callback
    compiled = controller is None and scenario.controller.compiled
    with callback(None if compiled and progress is True else progress, n, scenario.name,
                  unit="step") as report:
        if compiled:
            outcome = L.run_closed_loop(v.x0, v.plant, v.thrusters, v.disturbance, v.camera,
                                        v.propellers, v.reference, v.controller, v.sim, seed,
                                        rec, met)
            if report:
                report(n, n)
        else:
            if controller is None:
                controller = scenario.controller.make(scenario.thrusters,
                                                      scenario.simulation.period,
                                                      scenario.nominal_model, planned)
            outcome, error = run_python_loop(v, controller, seed, rec, met, report)
    ok = outcome == L.OUTCOME_COMPLETED
    status, message = run_status(outcome, met, scenario.simulation, error)
    metrics = metrics_dict(met, scenario, status, shaping)
    if getattr(controller, "solve_times", None):
        metrics["solve_time_mean"] = float(np.mean(controller.solve_times))
        metrics["solve_time_max"] = float(np.max(controller.solve_times))
        metrics["solve_time_p50"], metrics["solve_time_p95"] = (
            float(v) for v in np.percentile(controller.solve_times, [50, 95]))
        metrics["solves"] = len(controller.solve_times)
    if hasattr(controller, "failed_solves"):  # solves whose result was not used (NMPC)
        metrics["nmpc_failed_solves"] = int(controller.failed_solves)
    if hasattr(controller, "compute_time"):
        metrics["controller_us_per_step"] = controller.compute_time / max(
            metrics["steps_done"], 1) * 1e6
    rows = rec if ok else rec[: int(math.ceil(metrics["steps_done"] / max(record_every, 1)))]
    return SimulationResult(scenario, rows, metrics, status, message, L.OUTCOME_NAMES[outcome],
                            shaping)


def run_python_loop(v, controller, seed, rec, met, progress=None):
    """The closed loop with a controller driven from Python.

    Each period runs the kernels of the compiled loop around the controller
    (``camera_measure``, then ``finish_period`` on the same work vector), so
    the trace columns, metrics and divergence rules are the compiled loop's.
    The controller's ``output`` (if it has one of ``N_CTRL_OUT`` values)
    supplies the wrench, scale and yaw reference, its ``diagnostics()`` (if
    it has it) the internals of a recorded row; what it does not supply is
    NaN.

    Returns
    -------
    (int, str or None)
        The outcome code (``bsrtrack.kernels.loop.OUTCOME_*``) and, when the
        controller raised or did not return four forces, what went wrong.
    """
    from .kernels import camera as Kc
    from .kernels.outputs import N_CTRL_OUT, O_DIAG

    sp = v.sim
    h = sp[L.SP_H]
    n_steps, rec_every = int(sp[L.SP_N_STEPS]), int(sp[L.SP_REC_EVERY])
    # np.uint64: as a Python int a key >= 2**63 would not fit the int64
    # signature compiled for an earlier, smaller key.
    key_d, key_cam, key_c = (np.uint64(key) for key in L.stream_keys(seed))
    work = L.new_work(v.x0, v.thrusters)
    x = work[L.W_X:L.W_X + 6]
    out = work[L.W_OUT:L.W_OUT + N_CTRL_OUT]
    pose = work[L.W_POSE:L.W_POSE + 3]
    cs = work[L.W_CS:L.W_CS + Kc.N_CAMERA_STATE]
    M.metrics_reset(work[L.W_ACC:L.W_ACC + M.N_ACC])
    M.metrics_configure(work[L.W_ACC:L.W_ACC + M.N_ACC], sp[L.SP_SETTLE_BAND],
                        sp[L.SP_SETTLE_HOLD], sp[L.SP_LOST])
    met[M.M_DIVERGED_T] = np.nan
    diagnostics = getattr(controller, "diagnostics", None)
    outcome, error, k_done = L.OUTCOME_COMPLETED, None, 0
    for k in range(n_steps):
        t = k * h
        r = v.reference[k]
        Kc.camera_measure(v.camera, cs, x, k, key_cam, pose)
        try:
            p = (float(pose[0]), float(pose[1]), float(pose[2]))
            if k == 0:
                controller.reset(p, r)
            forces = np.asarray(controller.step(t, p, r), dtype=np.float64)
            if forces.shape != (4,):
                raise ValueError(f"step() returned {forces.shape} forces, not 4")
            if not np.isfinite(forces).all():  # the controller's fault, not the plant's
                raise ValueError(f"step() returned non-finite forces {forces.tolist()}")
            inner = getattr(controller, "output", None)  # read each step: it may be replaced
            if inner is not None and np.shape(inner) == (N_CTRL_OUT,):
                out[:] = inner
            else:
                out[:] = np.nan
            out[:4] = forces
            if rec_every > 0 and k % rec_every == 0:
                out[O_DIAG:] = diagnostics() if diagnostics is not None else np.nan
        except Exception as exc:  # a controller's failure ends the run with its message
            # One line: the status message is printed and written as one.
            outcome, error = L.OUTCOME_CONTROLLER_ERROR, " ".join(
                f"{type(exc).__name__}: {exc}".split())
            break
        code = L.finish_period(work, v.plant, v.thrusters, v.disturbance, v.propellers,
                               v.reference, sp, key_d, key_c, k, rec, met)
        k_done = k + 1
        if progress and k_done % max(n_steps // 200, 1) == 0:
            progress(k_done, n_steps)
        if code != L.RUNNING:
            outcome = code
            break
    M.metrics_finalize(work[L.W_ACC:L.W_ACC + M.N_ACC], met, k_done, int(sp[L.SP_SS_START]), h)
    return outcome, error
