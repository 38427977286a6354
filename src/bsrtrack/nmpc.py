"""Baseline: nonlinear MPC, compiled (``solver = "rti"``) or with CasADi (optional
extra ``bsrtrack[nmpc]``).

The CasADi version: multiple shooting over ``horizon`` seconds in intervals of ``dt``, on the
exact BSR model (eq. 3-4, with the scenario's nominal ``model``) driven by
the four propeller forces through eq. (5), the forces bounded to
``[f_min, f_max]`` (eq. 7).  The cost weighs position error, inertial
velocity error against the reference velocity, force deviation from
``f_static`` and force changes, with the last node weighted
``terminal_weight`` times.  The problem is re-solved every
``resolve_every`` control periods, warm-started from the previous solution
moved to the new time grid, and the first interval's forces are held in
between.

Each ingredient a practitioner would choose is a named option, so its
contribution can be measured (``bsrtrack.experiments.protocol`` ablates them):

- ``horizon`` / ``dt``: 24 s in 0.8 s intervals covers the yaw time constant
  ``m33 / d33`` (about 17 s); the first version's 8 s horizon limit-cycles
  in yaw on some plants.
- ``estimator``: ``"ekf"`` (an extended Kalman filter on the camera pose and
  the applied forces, with constant body-frame disturbance forces as extra
  states that enter the prediction model: offset-free tracking) or
  ``"difference"`` (filtered finite differences of the camera pose, no
  disturbance estimate).
- ``solver``: ``"rti"`` (default: the compiled Gauss-Newton real-time
  iteration of ``bsrtrack.kernels.nmpc``, ``iterations`` Gauss-Newton steps
  per solve; the configuration is then compiled like the PID and SMC, so
  ``simulate_batch``, ``sweep`` and ``tune`` run it, and CasADi is not
  needed), ``"ipopt"`` (CasADi, interior point, iterated to convergence: the
  reference) or ``"sqp-rti"`` (CasADi's ``sqpmethod`` with the QP solver
  ``qpsol``, a fixed small number of SQP iterations from the warm start).

Every solve's return status is checked and counted (``solve_status``).  A
failed solve is not applied: the controller falls back to the last
successful plan, advanced to the current time (``f_static`` if there is
none), counts it in ``failed_solves`` (the metric ``nmpc_failed_solves``)
and keeps its status in ``failed_statuses``.  Wall time of every solve is kept in
``solve_times``.  The compiled solver (``bsrtrack.kernels.nmpc``) follows the
same rules and counts its failed solves in its state; the closed loop reports
them as the same metric.
"""

import math
import time
from dataclasses import dataclass

import numpy as np

from ._validate import choice, fail, integer, nonnegative, positive
from .contract import CompiledController
from .errors import BsrtrackError, ConfigError, InputError
from .kernels import controllers as KC
from .kernels import nmpc as KN
from .kernels.ekf import EKF_SCRATCH, ekf_reset, ekf_update
from .kernels.guidance import filtered_rate
from .kernels.outputs import (
    N_CTRL_OUT,
    O_PSI_D,
    O_SCALE,
    O_TAU_R,
    O_TAU_R_DEM,
    O_TAU_U,
    O_TAU_U_DEM,
)
from .kernels.reference import VXR, VYR, XR, YR
from .model import BSRParams
from .thrusters import ThrusterParams

__all__ = ["NMPCConfig", "NMPCController", "CompiledNMPC", "require_casadi"]

ESTIMATORS = ("ekf", "difference")
SOLVERS = ("rti", "ipopt", "sqp-rti")
NX, ND, NU = 6, 3, 4


@dataclass(frozen=True)
class NMPCConfig:
    """NMPC baseline settings.

    Attributes
    ----------
    horizon : float
        Prediction horizon [s]; it should cover the yaw time constant
        ``m33 / d33`` (16.7 s for Table I).
    dt : float
        Shooting interval [s].
    substeps : int
        RK4 steps per interval in the prediction model.
    resolve_every : int
        Control periods between solves (10: every 0.2 s at 50 Hz).
    q_pos, q_vel : float
        Weights on position error [1/m^2] and velocity error [s^2/m^2].
    r_force, r_rate : float
        Weights on force deviation from f_static and on force changes [1/N^2].
    terminal_weight : float
        Multiplier of the last node's position and velocity cost.
    estimator : {"ekf", "difference"}
        State estimate from the camera: EKF with disturbance states, or
        filtered finite differences without them.
    solver : {"rti", "ipopt", "sqp-rti"}
        Solver (see the module docstring): compiled real-time iteration, or
        CasADi's IPOPT or SQP.
    iterations : int
        ``rti``: Gauss-Newton iterations per solve (1: the real-time iteration).
    qp_max_iter : int
        ``rti``: active-set iteration cap of each QP (a QP that reaches it is
        a failed solve).
    qpsol : str
        QP solver of ``sqp-rti`` (CasADi plugin name: qrqp, osqp, hpipm...).
    max_iter : int
        Iteration limit per solve of the CasADi solvers (IPOPT iterations, or
        SQP iterations).
    derivative_filter : float
        Time constant of the finite-difference velocity filter [s].
    ekf_pose_std : tuple of 3 float
        Camera noise the EKF assumes: x, y [m], psi [rad].
    ekf_force_std : tuple of 3 float
        Per-period random force the EKF assumes on surge, sway [N], yaw [N m]
        (Table I's uniform disturbances have std bound / sqrt(3)).
    ekf_dist_rate : tuple of 3 float
        Random-walk rate of the disturbance states [N/sqrt(s), N m/sqrt(s)].
    """

    horizon: float = 24.0
    dt: float = 0.8
    substeps: int = 2
    resolve_every: int = 10
    q_pos: float = 100.0
    q_vel: float = 10.0
    r_force: float = 0.01
    r_rate: float = 1.0
    terminal_weight: float = 1.0
    estimator: str = "ekf"
    solver: str = "rti"
    iterations: int = 1
    qp_max_iter: int = 200
    qpsol: str = "osqp"
    max_iter: int = 50
    derivative_filter: float = 0.1
    ekf_pose_std: tuple = (0.001, 0.001, 0.002)
    ekf_force_std: tuple = (0.06, 0.06, 0.005)
    ekf_dist_rate: tuple = (0.01, 0.01, 0.001)

    reference_size = 4  # the cost uses the reference velocity

    @property
    def compiled(self):
        """True for ``solver = "rti"``: the controller runs in the compiled loop."""
        return self.solver == "rti"

    @property
    def preview(self):
        """Reference time the controller reads beyond the current instant [s]."""
        return self.intervals * self.dt

    def __post_init__(self):
        positive(self, "horizon", "dt")
        nonnegative(self, "q_pos", "q_vel", "r_force", "r_rate", "terminal_weight",
                    "derivative_filter")
        choice(self, "estimator", ESTIMATORS)
        choice(self, "solver", SOLVERS)
        for name in ("substeps", "resolve_every", "max_iter", "qp_max_iter"):
            integer(self, name, 1, 10_000)
        integer(self, "iterations", 1, 50)
        for name in ("ekf_pose_std", "ekf_force_std", "ekf_dist_rate"):
            v = getattr(self, name)
            if len(v) != 3 or not all(isinstance(x, (int, float)) and x > 0 for x in v):
                fail(self, name, "must be 3 numbers > 0", v)
            object.__setattr__(self, name, tuple(float(x) for x in v))
        if self.horizon < self.dt:
            fail(self, "horizon", f"must be >= dt ({self.dt} s)", self.horizon)
        if self.solver == "rti" and self.intervals > KN.MAX_INTERVALS:
            fail(self, "horizon", f"must be at most {KN.MAX_INTERVALS} intervals of dt with "
                 f"solver = 'rti' (<= {KN.MAX_INTERVALS * self.dt:g} s)", self.horizon)

    @property
    def intervals(self):
        """Shooting intervals N."""
        return max(int(round(self.horizon / self.dt)), 1)

    def as_array(self, period, model=None):
        """Kernel parameter vector (``kernels.nmpc.NMPC_PARAMS``) of ``solver = "rti"``."""
        m = model or BSRParams()
        qd, rd = ekf_noise(self, m, period)
        values = {"type": KC.TYPE_NMPC, "h": period, "model": m.as_array(),
                  "intervals": self.intervals, "dt": self.dt, "substeps": self.substeps,
                  "resolve_every": self.resolve_every, "q_pos": self.q_pos,
                  "q_vel": self.q_vel, "r_force": self.r_force, "r_rate": self.r_rate,
                  "terminal_weight": self.terminal_weight, "iterations": self.iterations,
                  "qp_max_iter": self.qp_max_iter,
                  "estimator": KN.EST_EKF if self.estimator == "ekf" else KN.EST_DIFFERENCE,
                  "tf": self.derivative_filter, "ekf_q": qd, "ekf_r": rd}
        return KN.NMPC_PARAMS.pack(values, np.zeros(KC.N_CTRL_PARAMS))

    def make(self, thrusters=None, period=0.02, model=None, trajectory=None):
        """The controller object (needs the trajectory: it predicts ahead)."""
        if self.compiled:
            return CompiledNMPC(self, thrusters, period, model, trajectory)
        return NMPCController(self, thrusters, period, model, trajectory)


def require_casadi():
    """Raise a one-line BsrtrackError now if CasADi is missing (before long runs)."""
    _casadi()


def _casadi():
    try:
        import casadi
    except ImportError:
        raise BsrtrackError("the NMPC baseline needs CasADi: pip install 'bsrtrack[nmpc]'") from None
    return casadi


def _dynamics(ca, m, a):
    """CasADi function ``xdot(x, f, d)``: eq. 3-4 driven by eq. 5, plus body-frame
    disturbance forces ``d = (d_u, d_v, d_r)``."""
    xs, us, ds = ca.SX.sym("x", NX), ca.SX.sym("f", NU), ca.SX.sym("d", ND)
    psi, u, v, r = xs[2], xs[3], xs[4], xs[5]
    tau_u = -us[0] + us[1] + us[2] - us[3]  # eq. 5
    tau_r = (-us[0] + us[1] - us[2] + us[3]) * a
    xdot = ca.vertcat(ca.cos(psi) * u - ca.sin(psi) * v, ca.sin(psi) * u + ca.cos(psi) * v, r,
                      (tau_u + ds[0] + m.m22 * v * r - m.d11 * u) / m.m11,
                      (ds[1] - m.m11 * u * r - m.d22 * v) / m.m22,
                      (tau_r + ds[2] - (m.m22 - m.m11) * u * v - m.d33 * r) / m.m33)  # eq. 3-4
    return ca.Function("xdot", [xs, us, ds], [xdot])


def _rk4(ca, f, h, n):
    """CasADi function ``x_next(x, f, d)``: ``n`` RK4 steps of ``h`` [s]."""
    xs, us, ds = ca.SX.sym("x", NX), ca.SX.sym("f", NU), ca.SX.sym("d", ND)
    xk = xs
    for _ in range(n):
        k1 = f(xk, us, ds)
        k2 = f(xk + h / 2 * k1, us, ds)
        k3 = f(xk + h / 2 * k2, us, ds)
        k4 = f(xk + h * k3, us, ds)
        xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("step", [xs, us, ds], [xk])


def _build_solver(cfg, thr, m):
    """CasADi NLP of the multiple-shooting problem; returns (solver, lbw, ubw, N).

    Decision vector, stage by stage: ``x0, f0, x1, f1, ..., xN``.  Parameters:
    initial state, disturbance forces, reference ``(xr, yr, vxr, vyr)`` per
    node, last applied forces.
    """
    ca = _casadi()
    N = cfg.intervals
    step = _rk4(ca, _dynamics(ca, m, thr.a), cfg.dt / cfg.substeps, cfg.substeps)
    P = ca.SX.sym("P", NX + ND + 4 * (N + 1) + NU)
    x0, dist = P[:NX], P[NX:NX + ND]
    R = ca.reshape(P[NX + ND:NX + ND + 4 * (N + 1)], 4, N + 1)
    u_last = P[NX + ND + 4 * (N + 1):]
    X = [ca.SX.sym(f"x{j}", NX) for j in range(N + 1)]
    U = [ca.SX.sym(f"f{j}", NU) for j in range(N)]
    cost, g = 0, [X[0] - x0]
    for j in range(N + 1):
        xj = X[j]
        c, s = ca.cos(xj[2]), ca.sin(xj[2])
        vx, vy = c * xj[3] - s * xj[4], s * xj[3] + c * xj[4]
        wj = cfg.terminal_weight if j == N else 1.0
        cost += wj * cfg.q_pos * ((xj[0] - R[0, j]) ** 2 + (xj[1] - R[1, j]) ** 2)
        cost += wj * cfg.q_vel * ((vx - R[2, j]) ** 2 + (vy - R[3, j]) ** 2)
        if j < N:
            g.append(X[j + 1] - step(xj, U[j], dist))
            cost += cfg.r_force * ca.sumsqr(U[j] - thr.f_static)
            cost += cfg.r_rate * ca.sumsqr(U[j] - (u_last if j == 0 else U[j - 1]))
    w = ca.vertcat(*[v for j in range(N) for v in (X[j], U[j])], X[N])
    nlp = {"x": w, "f": cost, "g": ca.vertcat(*g), "p": P}
    if cfg.solver == "ipopt":
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                "ipopt.max_iter": cfg.max_iter, "ipopt.tol": 1e-6,
                "ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-3}
        solver = ca.nlpsol("nmpc", "ipopt", nlp, opts)
    else:
        opts = {"qpsol": cfg.qpsol, "max_iter": cfg.max_iter, "print_header": False,
                "print_iteration": False, "print_status": False, "print_time": False,
                "error_on_fail": False, "convexify_strategy": "regularize",
                "qpsol_options": {"error_on_fail": False}}
        if cfg.qpsol == "qrqp":
            opts["qpsol_options"].update({"print_iter": False, "print_header": False,
                                          "print_info": False})
        elif cfg.qpsol == "osqp":
            opts["qpsol_options"]["osqp"] = {"verbose": False}
        solver = ca.nlpsol("nmpc", "sqpmethod", nlp, opts)
    stage = np.concatenate([np.full(NX, -np.inf), np.full(NU, thr.f_min)])
    lbw = np.concatenate([np.tile(stage, N), np.full(NX, -np.inf)])
    stage = np.concatenate([np.full(NX, np.inf), np.full(NU, thr.f_max)])
    ubw = np.concatenate([np.tile(stage, N), np.full(NX, np.inf)])
    return solver, lbw, ubw, N


def solve_succeeded(stats, solver):
    """Whether a solve's return status counts as a usable plan.

    IPOPT: converged, or stopped at an acceptable point.  SQP with a fixed
    iteration budget (the real-time iteration): converged or at its
    iteration limit (any other status, such as a failed QP, is a failure).
    """
    status = str(stats.get("return_status", ""))
    if solver == "ipopt":
        return status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    if stats.get("success", False):
        return True
    return status.lower() == "maximum_iterations_exceeded"


class _EKF:
    """The NMPC's extended Kalman filter (``bsrtrack.kernels.ekf``, the kernel the
    compiled controller runs) on ``[x, y, psi, u, v, r, d_u, d_v, d_r]``."""

    def __init__(self, cfg, thr, m, period):
        self.a = float(thr.a)
        self.p = m.as_array()
        self.h = float(period)
        self.q, self.r = ekf_noise(cfg, m, period)
        self.z = np.zeros(NX + ND)
        self.P = np.eye(NX + ND)
        self._scratch = np.empty(EKF_SCRATCH)

    def reset(self, pose):
        x, y, psi = (float(v) for v in pose)
        ekf_reset(self.z, self.P, x, y, psi)

    def update(self, pose, forces):
        x, y, psi = (float(v) for v in pose)
        ekf_update(self.z, self.P, x, y, psi, np.asarray(forces, dtype=np.float64), self.a,
                   self.p, self.h, self.q, self.r, self._scratch)
        return self.z


def ekf_noise(cfg, m, period):
    """Process noise per period (9,) and camera noise (3,) variances of the EKF.

    Velocity noise from ``ekf_force_std`` over the period through the masses,
    a random walk of ``ekf_dist_rate`` for the disturbance states, and a
    tiny floor on the pose (its model is exact kinematics).
    """
    masses = np.array([m.m11, m.m22, m.m33])
    qv = (np.array(cfg.ekf_force_std) / masses * period) ** 2
    qd = np.array(cfg.ekf_dist_rate) ** 2 * period
    return np.concatenate([np.full(3, 1e-12), qv, qd]), np.array(cfg.ekf_pose_std) ** 2


class NMPCController:
    """The NMPC baseline with the common controller interface (see `NMPCConfig`).

    Attributes after a run: ``solve_times`` [s] per solve, ``solve_status``
    (a count per return status), ``failed_solves`` and ``failed_statuses``
    (solves not applied),
    ``compute_time`` [s] spent in ``step``.
    """

    def __init__(self, config, thrusters=None, period=0.02, model=None, trajectory=None):
        if trajectory is None:
            raise ConfigError("the NMPC needs the reference trajectory to predict ahead")
        self.config = config
        self.thrusters = thrusters or ThrusterParams()
        self.model = model or BSRParams()
        self.period = float(period)
        self.trajectory = trajectory
        self.solver, self.lbw, self.ubw, self.N = _build_solver(config, self.thrusters, self.model)
        self._ekf = (_EKF(config, self.thrusters, self.model, self.period)
                     if config.estimator == "ekf" else None)
        self.output = np.full(N_CTRL_OUT, np.nan)
        self.reset((0.0, 0.0, 0.0), None)

    def reset(self, pose, reference):
        """Start the estimate at rest at ``pose`` and the plan at f_static."""
        x, y, psi = (float(v) for v in pose)
        self._prev = np.array([x, y, psi])
        self._rate = np.zeros(3)
        self._psi = psi
        self._forces = np.full(NU, self.thrusters.f_static)
        if self._ekf is not None:
            self._ekf.reset(self._prev)
        self._k = 0
        self._w = self._lam_x = self._lam_g = None
        self._plan = None  # (time of node 0, forces per interval) of the last good solve
        self.solve_times = []
        self.solve_status = {}
        self.failed_solves = 0
        self.failed_statuses = []
        self.compute_time = 0.0

    def _estimate(self, pose):
        """State ``[x, y, psi, u, v, r]`` and disturbance forces from the camera pose."""
        x, y, psi = (float(v) for v in pose)
        self._psi += math.remainder(psi - self._psi, 2 * math.pi)  # unwrap
        meas = np.array([x, y, self._psi])
        if self._ekf is not None:
            z = self._ekf.update(meas, self._forces) if self._k > 0 else self._ekf.z
            return z[:NX].copy(), z[NX:].copy()
        for i in range(3):
            self._rate[i] = filtered_rate(self._prev[i], meas[i], self._rate[i], self.period,
                                          self.config.derivative_filter)
        self._prev = meas
        c, s = math.cos(self._psi), math.sin(self._psi)
        vx, vy, r = self._rate
        return np.array([x, y, self._psi, c * vx + s * vy, -s * vx + c * vy, r]), np.zeros(ND)

    def _warm_start(self, x0):
        """The previous solution moved forward by one resolve period (or a rest plan)."""
        n = self.N
        if self._w is None:
            stage = np.concatenate([x0, self._forces])
            return np.concatenate([np.tile(stage, n), x0])
        w = self._w
        X = np.vstack([w[j * (NX + NU):j * (NX + NU) + NX] for j in range(n)] + [w[-NX:]])
        U = np.vstack([w[j * (NX + NU) + NX:(j + 1) * (NX + NU)] for j in range(n)])
        frac = self.config.resolve_every * self.period / self.config.dt
        src = np.minimum(np.arange(n + 1) + frac, n)
        lo = np.floor(src).astype(int)
        hi = np.minimum(lo + 1, n)
        a = (src - lo)[:, None]
        Xs = (1 - a) * X[lo] + a * X[hi]
        Xs[0] = x0
        Us = U[np.minimum(lo[:n], n - 1)]
        return np.concatenate([np.concatenate([Xs[:n], Us], axis=1).ravel(), Xs[n]])

    def _solve(self, t, x0, dist):
        tab = self.trajectory.table(t + self.config.dt * np.arange(self.N + 1))
        ref = tab[:, [XR, YR, VXR, VYR]].T.reshape(-1, order="F")
        p = np.concatenate([x0, dist, ref, self._forces])
        w0 = self._warm_start(x0)
        args = {}
        if self._lam_x is not None:
            args = {"lam_x0": self._lam_x, "lam_g0": self._lam_g}
        t0 = time.perf_counter()
        sol = self.solver(x0=w0, p=p, lbx=self.lbw, ubx=self.ubw, lbg=0.0, ubg=0.0, **args)
        self.solve_times.append(time.perf_counter() - t0)
        stats = self.solver.stats()
        status = str(stats.get("return_status", "unknown"))
        self.solve_status[status] = self.solve_status.get(status, 0) + 1
        w = np.array(sol["x"]).ravel()
        ok = solve_succeeded(stats, self.config.solver) and np.isfinite(w).all()
        if ok:
            self._w = w
            self._lam_x = np.array(sol["lam_x"]).ravel()
            self._lam_g = np.array(sol["lam_g"]).ravel()
            U = np.vstack([w[j * (NX + NU) + NX:(j + 1) * (NX + NU)] for j in range(self.N)])
            self._plan = (t, U)
        else:
            self.failed_solves += 1
            self.failed_statuses.append(status)
            self._lam_x = self._lam_g = None
        self._forces = self._planned_forces(t)

    def _planned_forces(self, t):
        """Forces of the last good plan at time ``t`` (f_static without one)."""
        if self._plan is None:
            return np.full(NU, self.thrusters.f_static)
        t_plan, U = self._plan
        j = min(int((t - t_plan) / self.config.dt + 1e-9), self.N - 1)
        return np.clip(U[j], self.thrusters.f_min, self.thrusters.f_max)

    def step(self, t, pose, reference):
        """One control period: returns the propeller forces ``[f1..f4]`` [N]."""
        t_start = time.perf_counter()
        x0, dist = self._estimate(pose)
        if self._k % self.config.resolve_every == 0:
            self._solve(float(t), x0, dist)
        self._k += 1
        f = self._forces
        tau_u = -f[0] + f[1] + f[2] - f[3]
        tau_r = (-f[0] + f[1] - f[2] + f[3]) * self.thrusters.a
        out = self.output
        out[:4] = f
        out[O_TAU_U_DEM] = out[O_TAU_U] = tau_u
        out[O_TAU_R_DEM] = out[O_TAU_R] = tau_r
        out[O_SCALE] = 1.0
        out[O_PSI_D] = np.nan
        self.compute_time += time.perf_counter() - t_start
        return f.copy()


class CompiledNMPC(CompiledController):
    """The compiled NMPC (``solver = "rti"``) with the common controller interface.

    The closed loop runs the same kernel on the scenario's reference table;
    here each solve gets the horizon's rows from the trajectory (``t`` of
    `step` is the time of the reference).  Attributes: ``solves``,
    ``failed_solves``, ``status`` (QP status of the last solve,
    ``bsrtrack.kernels.qp.QP_STATUS_NAMES``; -1 for a non-finite plan), and
    those of `bsrtrack.contract.CompiledController`.
    """

    def __init__(self, config, thrusters=None, period=0.02, model=None, trajectory=None):
        if trajectory is None:
            raise ConfigError("the NMPC needs the reference trajectory to predict ahead")
        super().__init__(config, thrusters, period, model)
        self.trajectory = trajectory
        self.state = np.zeros(KC.state_size(self.params))  # state and work space
        self.output[:] = np.nan
        n_rows = int(math.ceil(config.preview / self.period)) + 2
        self._offsets = np.arange(n_rows) * self.period
        self._table = None

    def _rows(self, t):
        self._table = np.ascontiguousarray(self.trajectory.table(t + self._offsets))
        return self._table

    def reset(self, pose, reference):
        x, y, psi = (float(v) for v in pose)
        KC.controller_reset(self.state, self.params, x, y, psi, self._rows(0.0), 0)

    def step(self, t, pose, reference):
        """One control period: returns the propeller forces ``[f1..f4]`` [N]."""
        x, y, psi = (float(v) for v in pose)
        if not all(math.isfinite(v) for v in (x, y, psi)):
            raise InputError(f"pose {(x, y, psi)!r} is not finite: sample refused")
        if self._table is None or int(self.state[KN.NS_K]) % self.config.resolve_every == 0:
            self._rows(float(t))
        KC.controller_step(self.state, self.params, self.q, x, y, psi, self._table, 0,
                           self.output)
        return self.output[:4].copy()

    @property
    def solves(self):
        return int(self.state[KN.NS_SOLVES])

    @property
    def failed_solves(self):
        return int(self.state[KN.NS_FAILED])

    @property
    def status(self):
        return int(self.state[KN.NS_STATUS])
