"""Baseline: nonlinear MPC with CasADi and IPOPT (optional extra ``bsrtrack[nmpc]``).

Multiple shooting over ``horizon`` seconds in intervals of ``dt``, on the
exact BSR model (eq. 3-4, with the scenario's nominal ``model``) driven by
the four propeller forces through eq. (5), with the forces bounded to
``[f_min, f_max]`` (eq. 7).  The cost weighs position error, inertial
velocity error against the reference velocity, force deviation from
``f_static`` and force changes.  The problem is re-solved every
``resolve_every`` control periods, warm-started from the shifted previous
solution, and the first interval's forces are held in between.

Like the other controllers it sees only the camera: the velocities come
from filtered finite differences of the camera pose.  Wall time of every
solve is kept in ``solve_times``.

Every solve's IPOPT return status is checked.  A solve that does not end in
``Solve_Succeeded`` or ``Solved_To_Acceptable_Level`` is not used: the
controller falls back on the next interval of the last good plan (the plan
shifted by one interval, as the warm start does), and once that plan is used
up holds every propeller at ``f_static`` (no thrust beyond the static
force).  Failed solves are counted in ``failed_solves`` (the metric
``nmpc_failed_solves``) and their statuses kept in ``failed_statuses``.
"""

import math
import time
from dataclasses import dataclass

import numpy as np

from ._validate import fail, integer, nonnegative, positive
from .errors import BsrtrackError, ConfigError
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

__all__ = ["NMPCConfig", "NMPCController", "require_casadi"]

#: IPOPT return statuses whose solution is used.
_SOLVED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


@dataclass(frozen=True)
class NMPCConfig:
    """NMPC baseline settings.

    Attributes
    ----------
    horizon : float
        Prediction horizon [s]; about 8 s is needed on the as-printed robot
        (shorter horizons limit-cycle: the 0.11 N m yaw torque limit turns it slowly).
    dt : float
        Shooting interval [s].
    substeps : int
        RK4 steps per interval in the prediction model.
    resolve_every : int
        Control periods between solves.
    q_pos, q_vel : float
        Weights on position error [1/m^2] and velocity error [s^2/m^2].
    r_force, r_rate : float
        Weights on force deviation from f_static and on force changes [1/N^2].
    max_iter : int
        IPOPT iteration limit per solve.
    derivative_filter : float
        Time constant of the finite-difference velocity filter [s].
    """

    horizon: float = 8.0
    dt: float = 0.4
    substeps: int = 2
    resolve_every: int = 20
    q_pos: float = 100.0
    q_vel: float = 10.0
    r_force: float = 0.01
    r_rate: float = 0.1
    max_iter: int = 50
    derivative_filter: float = 0.1

    compiled = False

    def __post_init__(self):
        positive(self, "horizon", "dt")
        nonnegative(self, "q_pos", "q_vel", "r_force", "r_rate", "derivative_filter")
        for name in ("substeps", "resolve_every", "max_iter"):
            integer(self, name, 1, 10_000)
        if self.horizon < self.dt:
            fail(self, "horizon", f"must be >= dt ({self.dt} s)", self.horizon)

    @property
    def intervals(self):
        """Shooting intervals N."""
        return max(int(round(self.horizon / self.dt)), 1)

    def make(self, thrusters=None, period=0.02, model=None, trajectory=None):
        """The controller object (needs the trajectory: it predicts ahead)."""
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


def _build_solver(cfg, thr, m):
    """CasADi NLP of the multiple-shooting problem; returns (solver, bounds, sizes)."""
    ca = _casadi()
    N, nx, nu = cfg.intervals, 6, 4
    m11, m22, m33, d11, d22, d33 = (m.m11, m.m22, m.m33, m.d11, m.d22, m.d33)

    xs = ca.SX.sym("x", nx)
    us = ca.SX.sym("f", nu)
    psi, u, v, r = xs[2], xs[3], xs[4], xs[5]
    tau_u = -us[0] + us[1] + us[2] - us[3]  # eq. 5
    tau_r = (-us[0] + us[1] - us[2] + us[3]) * thr.a
    xdot = ca.vertcat(ca.cos(psi) * u - ca.sin(psi) * v, ca.sin(psi) * u + ca.cos(psi) * v, r,
                      (tau_u + m22 * v * r - d11 * u) / m11, (-m11 * u * r - d22 * v) / m22,
                      (tau_r - (m22 - m11) * u * v - d33 * r) / m33)  # eq. 3-4
    f = ca.Function("f", [xs, us], [xdot])
    h = cfg.dt / cfg.substeps
    xk = xs
    for _ in range(cfg.substeps):
        k1 = f(xk, us)
        k2 = f(xk + h / 2 * k1, us)
        k3 = f(xk + h / 2 * k2, us)
        k4 = f(xk + h * k3, us)
        xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    step = ca.Function("step", [xs, us], [xk])

    X = ca.SX.sym("X", nx, N + 1)
    U = ca.SX.sym("U", nu, N)
    P = ca.SX.sym("P", nx + 4 * (N + 1) + nu)  # x0, (xr, yr, vxr, vyr) per node, last forces
    x0 = P[:nx]
    R = ca.reshape(P[nx:nx + 4 * (N + 1)], 4, N + 1)
    u_last = P[nx + 4 * (N + 1):]
    cost = 0
    g = [X[:, 0] - x0]
    for j in range(N + 1):
        xj = X[:, j]
        c, s = ca.cos(xj[2]), ca.sin(xj[2])
        vx, vy = c * xj[3] - s * xj[4], s * xj[3] + c * xj[4]
        cost += cfg.q_pos * ((xj[0] - R[0, j]) ** 2 + (xj[1] - R[1, j]) ** 2)
        cost += cfg.q_vel * ((vx - R[2, j]) ** 2 + (vy - R[3, j]) ** 2)
        if j < N:
            g.append(X[:, j + 1] - step(xj, U[:, j]))
            cost += cfg.r_force * ca.sumsqr(U[:, j] - thr.f_static)
            prev = u_last if j == 0 else U[:, j - 1]
            cost += cfg.r_rate * ca.sumsqr(U[:, j] - prev)
    w = ca.vertcat(ca.reshape(X, -1, 1), ca.reshape(U, -1, 1))
    nlp = {"x": w, "f": cost, "g": ca.vertcat(*g), "p": P}
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.max_iter": cfg.max_iter, "ipopt.tol": 1e-6,
            "ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-3}
    solver = ca.nlpsol("nmpc", "ipopt", nlp, opts)
    lbw = np.concatenate([np.full(nx * (N + 1), -np.inf), np.full(nu * N, thr.f_min)])
    ubw = np.concatenate([np.full(nx * (N + 1), np.inf), np.full(nu * N, thr.f_max)])
    return solver, lbw, ubw, N


class NMPCController:
    """The NMPC baseline with the common controller interface (see `NMPCConfig`)."""

    def __init__(self, config, thrusters=None, period=0.02, model=None, trajectory=None):
        if trajectory is None:
            raise ConfigError("the NMPC needs the reference trajectory to predict ahead")
        self.config = config
        self.thrusters = thrusters or ThrusterParams()
        self.model = model or BSRParams()
        self.period = float(period)
        self.trajectory = trajectory
        self.solver, self.lbw, self.ubw, self.N = _build_solver(config, self.thrusters, self.model)
        self.output = np.full(N_CTRL_OUT, np.nan)
        self.solve_times = []
        self.failed_solves = 0
        self.failed_statuses = []
        self.compute_time = 0.0  # wall time spent in step() [s]
        self._k = 0
        self._w = self._lam_x = self._lam_g = None
        self._plan = None  # forces of the last good plan, one row per interval

    def reset(self, pose, reference):
        """Start the velocity estimate at rest and the plan at f_static."""
        x, y, psi = (float(v) for v in pose)
        self._prev = np.array([x, y, psi])
        self._rate = np.zeros(3)
        self._psi = psi
        self._forces = np.full(4, self.thrusters.f_static)
        self._k = 0
        self._w = None
        self._plan = None
        self.solve_times = []
        self.failed_solves = 0
        self.failed_statuses = []
        self.compute_time = 0.0

    def _estimate(self, pose):
        x, y, psi = (float(v) for v in pose)
        self._psi += math.remainder(psi - self._psi, 2 * math.pi)  # unwrap
        meas = np.array([x, y, self._psi])
        for i in range(3):
            self._rate[i] = filtered_rate(self._prev[i], meas[i], self._rate[i], self.period,
                                          self.config.derivative_filter)
        self._prev = meas
        c, s = math.cos(self._psi), math.sin(self._psi)
        vx, vy, r = self._rate
        return np.array([x, y, self._psi, c * vx + s * vy, -s * vx + c * vy, r])

    def _solve(self, t, x0):
        ca_args = {}
        tab = self.trajectory.table(t + self.config.dt * np.arange(self.N + 1))
        ref = tab[:, [XR, YR, VXR, VYR]].T.reshape(-1, order="F")
        p = np.concatenate([x0, ref, self._forces])
        if self._w is None:
            xs = np.tile(x0, self.N + 1)
            us = np.tile(self._forces, self.N)
            self._w = np.concatenate([xs, us])
        elif self._lam_x is not None:
            ca_args = {"lam_x0": self._lam_x, "lam_g0": self._lam_g}
        t0 = time.perf_counter()
        sol = self.solver(x0=self._w, p=p, lbx=self.lbw, ubx=self.ubw, lbg=0.0, ubg=0.0, **ca_args)
        self.solve_times.append(time.perf_counter() - t0)
        status = self.solver.stats().get("return_status", "unknown")
        w = np.array(sol["x"]).ravel()
        if status not in _SOLVED or not np.isfinite(w).all():
            self._fallback(status)
            return
        nx = 6 * (self.N + 1)
        X = w[:nx].reshape(self.N + 1, 6)
        U = w[nx:].reshape(self.N, 4)
        self._forces = np.clip(U[0], self.thrusters.f_min, self.thrusters.f_max)
        self._plan = U[1:]
        # Warm start: shift the plan one interval.
        Xs = np.vstack([X[1:], X[-1:]])
        Us = np.vstack([U[1:], U[-1:]])
        self._w = np.concatenate([Xs.ravel(), Us.ravel()])
        self._lam_x = np.array(sol["lam_x"]).ravel()
        self._lam_g = np.array(sol["lam_g"]).ravel()

    def _fallback(self, status):
        """A failed solve: the last good plan's next interval, else f_static."""
        self.failed_solves += 1
        self.failed_statuses.append(status)
        if self._plan is not None and len(self._plan):
            self._forces = np.clip(self._plan[0], self.thrusters.f_min, self.thrusters.f_max)
            self._plan = self._plan[1:]
        else:
            self._forces = np.full(4, self.thrusters.f_static)
            self._plan = None
        if self._w is not None:  # warm start from the shifted guess, not the failed iterate
            X = self._w[:6 * (self.N + 1)].reshape(self.N + 1, 6)
            U = self._w[6 * (self.N + 1):].reshape(self.N, 4)
            self._w = np.concatenate([np.vstack([X[1:], X[-1:]]).ravel(),
                                      np.vstack([U[1:], U[-1:]]).ravel()])
        self._lam_x = self._lam_g = None

    def step(self, t, pose, reference):
        """One control period: returns the propeller forces ``[f1..f4]`` [N]."""
        t_start = time.perf_counter()
        x0 = self._estimate(pose)
        if self._k % self.config.resolve_every == 0:
            self._solve(float(t), x0)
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
