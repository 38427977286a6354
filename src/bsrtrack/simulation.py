"""The closed-loop simulator: ``simulate(scenario) -> SimulationResult``."""

import math
from dataclasses import dataclass

import numpy as np

from .kernels import loop as L
from .kernels import metrics as M
from .scenario import Scenario

__all__ = ["simulate", "SimulationResult", "SUMMARY_KEYS", "scenario_vectors"]

#: The metrics written to summary.json for each scenario.
SUMMARY_KEYS = ("ed_ss", "etheta_ss_mean", "etheta_ss_max", "surge_ss", "v_ref",
                "converged", "saturated_fraction", "duration")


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


def metrics_dict(met, scenario, success):
    """Named metrics from the kernel's metric vector."""
    # Non-finite values (no steady window, no divergence) become None (JSON null).
    out = {name: float(v) if math.isfinite(v) else None for name, v in zip(M.METRIC_NAMES, met, strict=False)}
    out["converged"] = bool(success and out["ed_ss_max"] is not None
                            and out["ed_ss_max"] < scenario.simulation.converged_tol)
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
    success : bool
        False when the run diverged.
    message : str
    """

    names = L.TRACE_NAMES

    def __init__(self, scenario, trace, metrics, success, message):
        self.scenario = scenario
        self.trace = trace
        self.metrics = metrics
        self.success = success
        self.message = message
        self._index = {n: i for i, n in enumerate(self.names)}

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
        """The summary.json entry: ``SUMMARY_KEYS`` of ``metrics``."""
        return {k: self.metrics[k] for k in SUMMARY_KEYS}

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
    v = scenario_vectors(scenario, record_every)
    n = scenario.simulation.n_steps
    n_rec = -(-n // record_every) if record_every > 0 else 0
    rec = np.empty((n_rec, L.N_TRACE))
    met = np.zeros(M.N_MET)
    seed = v.seed if seed is None else int(seed)
    if controller is None and scenario.controller.compiled:
        ok = L.run_closed_loop(v.x0, v.plant, v.thrusters, v.disturbance, v.camera, v.propellers,
                               v.reference, v.controller, v.sim, seed, rec, met)
    else:
        if controller is None:
            controller = scenario.controller.make(scenario.thrusters, scenario.simulation.period,
                                                  scenario.nominal_model, scenario.trajectory)
        ok = run_python_loop(v, controller, seed, rec, met, progress)
    metrics = metrics_dict(met, scenario, ok)
    if getattr(controller, "solve_times", None):
        metrics["solve_time_mean"] = float(np.mean(controller.solve_times))
        metrics["solve_time_max"] = float(np.max(controller.solve_times))
        metrics["solve_time_p50"], metrics["solve_time_p95"] = (
            float(v) for v in np.percentile(controller.solve_times, [50, 95]))
        metrics["solves"] = len(controller.solve_times)
        metrics["solve_failures"] = int(getattr(controller, "failures", 0))
    if hasattr(controller, "compute_time"):
        metrics["controller_us_per_step"] = controller.compute_time / max(
            metrics["steps_done"], 1) * 1e6
    if ok:
        message = "completed"
        rows = rec
    else:
        t_div = met[M.M_DIVERGED_T]
        message = f"diverged at t = {t_div:.2f} s (non-finite or absurd state)"
        rows = rec[: int(math.ceil(metrics["steps_done"] / max(record_every, 1)))]
    return SimulationResult(scenario, rows, metrics, ok, message)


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
