"""Output-error identification of the BSR plant (eq. 3-4) by multiple shooting.

The model is the simulator's own: the four logged propeller forces give the
surge force and yaw moment by eq. (5) (`bsrtrack.kernels.thrust.wrench_kernel`)
and the state is advanced by the plant's RK4 (`bsrtrack.kernels.model.rk4_step`),
``substeps`` steps per sample with the forces held, as ``simulate`` does.
Nothing of the model is written here.

Multiple shooting: the log is cut into segments of ``segment`` seconds,
each with its own free initial state ``(x, y, psi, u, v, r)``; the plant
parameters are shared.  The residuals are the simulated minus the measured
pose of every sample, heading wrapped, divided by the noise level of its
channel (estimated from the residuals and refitted once).  The plant
parameters are fitted as their logarithms: positive by construction, and
the six columns of the Jacobian are then relative sensitivities of similar
size.  Segments are independent given the parameters, so a long log's
process noise (random forces, a current) resets at every segment instead of
accumulating, and a block bootstrap resamples whole segments.

Camera latency ``d`` (whole samples) aligns the pose measured at sample
``k + d`` with the state at sample ``k``; "auto" picks the ``d`` with the
lowest cost on a short fit.
"""

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit, prange

from ..errors import BsrtrackError
from ..kernels.common import wrap_angle
from ..kernels.model import PLANT, rk4_step
from ..kernels.thrust import wrench_kernel

__all__ = ["PARAMS", "CHANNELS", "IdentError", "NotIdentifiable", "Data", "FitResult",
           "prepare", "fit", "simulate_poses", "identifiability", "validate", "bootstrap"]

#: Plant parameters identified, in the kernel's order.
PARAMS = PLANT.names
#: The motion that carries each parameter's information (for messages).
CHANNELS = {"m11": "surge", "d11": "surge", "m22": "sway (turns at speed)",
            "d22": "sway (turns at speed)", "m33": "yaw", "d33": "yaw"}
#: A parameter with a larger relative standard error than this is not identifiable.
REL_SE_LIMIT = 0.2
#: A relative standard error above this (the data do not tell the value within a factor
#: of 1.6) means the motion was absent, not merely short.
NEVER_EXCITED = 0.5
#: Initial noise levels of the weights (x and y [m], psi [rad]), before re-estimation.
SIGMA0 = (0.005, 0.005, 0.01)


class IdentError(BsrtrackError):
    """The identification failed (solver status, diverged simulation): no result."""


class NotIdentifiable(BsrtrackError):
    """A parameter the data cannot determine (names it and the motion it needs)."""


@njit(cache=True, error_model="numpy")
def simulate_poses(p, a, x0, forces, h, substeps, vcx, vcy, out):
    """Poses of the plant driven by logged propeller forces from state ``x0``.

    Parameters
    ----------
    p : ndarray, shape (6,)
        Plant ``[m11, m22, m33, d11, d22, d33]``.
    a : float
        Yaw moment arm [m] of eq. (5).
    x0 : ndarray, shape (6,)
        Initial state ``[x, y, psi, u, v, r]``.
    forces : ndarray, shape (n, 4)
        ``f1..f4`` [N] held over each sample period.
    h : float
        Sample period [s].
    substeps : int
        RK4 steps per period.
    vcx, vcy : float
        Constant ocean current [m/s] (world frame).
    out : ndarray, shape (n, 3)
        Receives ``(x, y, psi)`` at the start of every period (``out[0]`` is
        ``x0``'s pose).

    Returns
    -------
    bool
        False when the state became non-finite (the rest of ``out`` is NaN).
    """
    x = x0.copy()
    dt = h / substeps
    for k in range(forces.shape[0]):
        out[k, 0], out[k, 1], out[k, 2] = x[0], x[1], x[2]
        tu, tr = wrench_kernel(forces[k], a)
        for _ in range(substeps):
            rk4_step(x, tu, 0.0, tr, p, dt, vcx, vcy)
        if not (math.isfinite(x[0]) and math.isfinite(x[1]) and math.isfinite(x[2])
                and abs(x[3]) < 1e3 and abs(x[4]) < 1e3 and abs(x[5]) < 1e3):
            out[k + 1:, :] = np.nan
            return False
    return True


@njit(cache=True, error_model="numpy")
def _segment_residual(p, a, x0, forces, pose, w, h, substeps, vcx, vcy, sim, out):
    """Weighted simulated-minus-measured poses of one segment into ``out`` (3 per sample);
    returns the sum of squares (inf when the simulation diverged)."""
    n = forces.shape[0]
    if not simulate_poses(p, a, x0, forces, h, substeps, vcx, vcy, sim):
        return np.inf
    ss = 0.0
    for k in range(n):
        e0 = (sim[k, 0] - pose[k, 0]) * w[0]
        e1 = (sim[k, 1] - pose[k, 1]) * w[1]
        e2 = wrap_angle(sim[k, 2] - pose[k, 2]) * w[2]
        out[3 * k], out[3 * k + 1], out[3 * k + 2] = e0, e1, e2
        ss += e0 * e0 + e1 * e1 + e2 * e2
    return ss


#: Finite-difference steps of the initial state (x, y [m], psi [rad], u, v [m/s], r [rad/s]).
_STATE_STEP = np.array([1e-6, 1e-6, 1e-7, 1e-7, 1e-7, 1e-7])


@njit(cache=True, error_model="numpy")
def _state_jacobian(p, a, x, fs, ps, w, h, substeps, vcx, vcy, sim, r, rt, J):
    """Forward-difference Jacobian ``J`` (3n, 6) of a segment's residuals ``r`` at ``x``."""
    for j in range(6):
        xj = x.copy()
        xj[j] += _STATE_STEP[j]
        _segment_residual(p, a, xj, fs, ps, w, h, substeps, vcx, vcy, sim, rt)
        for i in range(r.shape[0]):
            J[i, j] = (rt[i] - r[i]) / _STATE_STEP[j]


@njit(cache=True, error_model="numpy", parallel=True)
def _project(p, a, states, starts, lengths, offsets, forces, pose, w, h, substeps, vcx, vcy,
             out, max_iter):
    """For parameters ``p``, fit every segment's initial state (in place) and write the
    weighted residuals at the fitted states into ``out`` (variable projection).

    Each segment is a 6-unknown least-squares problem, nearly linear in the
    initial state: Levenberg-Marquardt steps (undamped while they lower the
    cost) with a forward-difference Jacobian, until the step is below 1e-10
    of the state's size (the projected residual is then smooth in ``p`` to
    the outer solver's finite differences).  Returns the number of segments that did not
    converge, or -1 if one diverged.
    """
    flags = np.zeros(starts.shape[0], dtype=np.int64)  # 1: not converged, -1: diverged
    for s in prange(starts.shape[0]):  # segments are independent: one per thread
        i0, n, o = starts[s], lengths[s], offsets[s]
        fs = forces[i0:i0 + n]
        ps = pose[i0:i0 + n]
        sim = np.empty((n, 3))
        r = np.empty(3 * n)
        rt = np.empty(3 * n)
        J = np.empty((3 * n, 6))
        x = states[s].copy()
        cost = _segment_residual(p, a, x, fs, ps, w, h, substeps, vcx, vcy, sim, r)
        if not np.isfinite(cost):
            flags[s] = -1
            continue
        lam = 0.0
        converged = False
        fresh = False
        for _ in range(max_iter):
            if not fresh:
                _state_jacobian(p, a, x, fs, ps, w, h, substeps, vcx, vcy, sim, r, rt, J)
                A = J.T @ J
                g = J.T @ r
                fresh = True
            M = A.copy()
            for j in range(6):
                M[j, j] += lam * A[j, j] + 1e-12 * (A[j, j] + 1.0)
            dx = -np.linalg.solve(M, g)
            small = True
            for j in range(6):
                if abs(dx[j]) > 1e-10 * (1.0 + abs(x[j])):
                    small = False
            if small:
                converged = True  # at the minimum to rounding
                break
            xt = x + dx
            ct = _segment_residual(p, a, xt, fs, ps, w, h, substeps, vcx, vcy, sim, rt)
            if ct <= cost:
                x = xt
                cost = ct
                r[:] = rt
                lam = 0.1 * lam if lam > 1e-6 else 0.0
                fresh = False
            else:
                lam = 1e-3 if lam == 0.0 else 10.0 * lam
        if not converged:
            flags[s] = 1
        states[s] = x
        out[o:o + 3 * n] = r
    if np.any(flags < 0):
        return -1
    return int(np.sum(flags))


@dataclass(frozen=True)
class Data:
    """Logs aligned for the camera latency and cut into segments.

    Attributes
    ----------
    pose, forces : ndarray, shape (N, 3), (N, 4)
        All logs, aligned, one after the other.
    t : ndarray, shape (N,)
        Their times [s] (of the state, i.e. of the forces).
    starts, lengths : ndarray of int, shape (S,)
        Each segment's first sample and length.
    log_index : ndarray of int, shape (S,)
        Which log a segment comes from.
    h : float
        Sample period [s].
    latency : int
        Camera latency applied [samples].
    """

    pose: np.ndarray
    forces: np.ndarray
    t: np.ndarray
    starts: np.ndarray
    lengths: np.ndarray
    log_index: np.ndarray
    h: float
    latency: int

    def subset(self, idx):
        """The same data with only segments ``idx`` (repeats allowed)."""
        idx = np.asarray(idx, dtype=np.int64)
        return Data(self.pose, self.forces, self.t, self.starts[idx], self.lengths[idx],
                    self.log_index[idx], self.h, self.latency)

    @property
    def n_segments(self):
        return len(self.starts)


def prepare(logs, h, segment, latency=0):
    """Align ``logs`` for ``latency`` samples and cut them into ``segment``-second pieces.

    A remainder shorter than half a segment is dropped.
    """
    n_seg = max(int(round(segment / h)), 4)
    poses, forces, times, starts, lengths, which = [], [], [], [], [], []
    base = 0
    for j, log in enumerate(logs):
        n = len(log.t) - latency
        pz = np.array(log.pose[latency:], dtype=np.float64)
        pz[:, 2] = np.unwrap(pz[:, 2])
        poses.append(pz)
        forces.append(np.ascontiguousarray(log.forces[:n], dtype=np.float64))
        times.append(np.asarray(log.t[:n], dtype=np.float64))
        for i0 in range(0, n, n_seg):
            m = min(n_seg, n - i0)
            if m >= max(n_seg // 2, 4):
                starts.append(base + i0)
                lengths.append(m)
                which.append(j)
        base += n
    return Data(np.concatenate(poses), np.concatenate(forces), np.concatenate(times),
                np.asarray(starts, np.int64), np.asarray(lengths, np.int64),
                np.asarray(which, np.int64), float(h), int(latency))


def initial_states(data):
    """Each segment's state at its first sample from the measured poses: the pose,
    and body velocities from a line fitted to its first 0.2 s (at least 5 samples)."""
    out = np.empty((data.n_segments, 6))
    for s, (i0, n) in enumerate(zip(data.starts, data.lengths, strict=True)):
        m = min(max(5, int(round(0.2 / data.h))), n)
        tt = np.arange(m) * data.h
        seg = data.pose[i0:i0 + m]
        vx, vy, r = (np.polyfit(tt, seg[:, i], 1)[0] for i in range(3))
        c, sn = math.cos(seg[0, 2]), math.sin(seg[0, 2])
        out[s] = (seg[0, 0], seg[0, 1], seg[0, 2], c * vx + sn * vy, -sn * vx + c * vy, r)
    return out


class _Problem:
    """The outer least-squares problem over ``z = [log p (6), current (0 or 2)]``.

    Its residual is the projected one: every call fits the segments' initial
    states for the given parameters (`_project`, warm-started from the last
    call's states) and returns the weighted residuals at them.
    """

    def __init__(self, data, a, substeps, sigma, fit_current=False, states=None):
        self.d = data
        self.a = float(a)
        self.substeps = int(substeps)
        self.w = 1.0 / np.asarray(sigma, dtype=np.float64)
        self.n_cur = 2 if fit_current else 0
        self.n = 6 + self.n_cur
        self.offsets = np.concatenate([[0], np.cumsum(3 * data.lengths)[:-1]]).astype(np.int64)
        self.m = int(3 * data.lengths.sum())
        self.states = np.ascontiguousarray(initial_states(data) if states is None else states,
                                           dtype=np.float64).copy()
        self.unconverged = 0

    def unpack(self, z):
        p = np.exp(np.asarray(z[:6], dtype=np.float64))
        cur = (float(z[6]), float(z[7])) if self.n_cur else (0.0, 0.0)
        return p, cur

    def residuals(self, p, cur, max_iter=50):
        out = np.empty(self.m)
        d = self.d
        bad = _project(p, self.a, self.states, d.starts, d.lengths, self.offsets, d.forces,
                       d.pose, self.w, d.h, self.substeps, cur[0], cur[1], out, max_iter)
        if bad < 0:
            out[:] = 1e6  # a diverging trial point: large and finite, the solver steps back
            self.states = initial_states(d)
        else:
            self.unconverged = bad
        return out

    def __call__(self, z):
        p, cur = self.unpack(z)
        return self.residuals(p, cur)

    def segment_rows(self):
        """Row ranges ``(start, stop)`` of each segment's residuals."""
        return [(int(o), int(o + 3 * n)) for o, n in zip(self.offsets, self.d.lengths,
                                                          strict=True)]


def _solve(prob, z0, max_nfev=100, tol=1e-8):
    """scipy's least_squares (trust region reflective) on ``prob``; a failed solve raises
    `IdentError`."""
    from scipy.optimize import least_squares
    try:
        res = least_squares(prob, z0, method="trf", x_scale=1.0, diff_step=1e-6,
                            ftol=tol, xtol=tol, gtol=tol, max_nfev=max_nfev)
    except ValueError as exc:  # non-finite residuals at the start
        raise IdentError(f"least_squares refused the problem: {exc}") from None
    if res.status <= 0 or not np.all(np.isfinite(res.x)):
        raise IdentError(f"least_squares did not converge (status {res.status}: {res.message}) "
                         f"after {res.nfev} evaluations")
    prob(res.x)  # the states at the solution (the last call may have been a trial point)
    if np.any(np.abs(res.fun) >= 1e6):
        raise IdentError("the fitted model diverges on some segment; check the log's forces "
                         "and the --scenario's thrust geometry")
    if prob.unconverged:
        raise IdentError(f"the initial states of {prob.unconverged} segments did not converge "
                         "at the solution")
    return res


@dataclass
class FitResult:
    """A converged fit.

    Attributes
    ----------
    p : ndarray, shape (6,)
        Estimates ``[m11, m22, m33, d11, d22, d33]``.
    current : tuple
        Fitted constant current [m/s] (zeros when not fitted).
    states : ndarray, shape (S, 6)
        Each segment's fitted initial state.
    sigma : ndarray, shape (3,)
        Residual standard deviations (x, y [m], psi [rad]) the weights use.
    cov : ndarray, shape (6 + nc, 6 + nc)
        Covariance of ``(log p, current)`` from the Jacobian, ``(J^T J)^-1 s^2``
        (white residuals).
    cov_robust : ndarray
        The cluster-robust (sandwich) covariance ``A^-1 B A^-1`` with ``A = J^T J``
        and ``B`` the sum over segments of ``(J_s^T r_s)(J_s^T r_s)^T``: holds when
        the residuals within a segment are correlated (random forces, a current).
    se_log, se_log_robust : ndarray
        Standard errors of ``log p`` (relative standard errors of ``p``), from
        ``cov`` and ``cov_robust``.
    corr : ndarray, shape (6, 6)
        Correlations of the six ``log p`` (from ``cov_robust``).
    rms : ndarray, shape (3,)
        RMS of the unweighted residuals per channel.
    nfev, status, message, cost
        least_squares' report (final pass).
    """

    p: np.ndarray
    current: tuple
    states: np.ndarray
    sigma: np.ndarray
    cov: np.ndarray
    cov_robust: np.ndarray
    se_log: np.ndarray
    se_log_robust: np.ndarray
    corr: np.ndarray
    rms: np.ndarray
    nfev: int
    status: int
    message: str
    cost: float
    residuals: np.ndarray = field(repr=False, default=None)


def identifiability(jac, names=PARAMS, limit=REL_SE_LIMIT):
    """Relative standard errors from a weighted (projected) Jacobian, and the parameters
    above ``limit``.

    The Fisher information of the weighted output-error problem is
    ``F = J^T J`` (``J`` of the residuals with the segments' initial states
    projected out, so ``[F^-1]_ii`` is the marginal variance of ``log p_i``).
    A column that is (nearly) zero carries no information at all: "never
    excited".

    Returns
    -------
    rel_se : ndarray, shape (len(names),)
    inv : ndarray
        ``F^-1`` (inf where ``F`` is singular).
    bad : list of (name, rel_se, never_excited)
    """
    J = np.asarray(jac, dtype=np.float64)
    F = J.T @ J
    col = np.diag(F)[:len(names)]
    never = col <= 1e-9 * max(col.max(), 1e-300)
    try:
        inv = np.linalg.inv(F)
        var = np.diag(inv)[:len(names)]
        if not np.all(np.isfinite(inv)):
            raise np.linalg.LinAlgError
    except np.linalg.LinAlgError:
        inv = np.full(F.shape, np.inf)
        var = np.full(len(names), np.inf)
    rel = np.sqrt(np.where(var > 0, var, np.inf))
    rel = np.where(never, np.inf, rel)
    bad = [(nm, float(r), bool(nv)) for nm, r, nv in zip(names, rel, never, strict=True)
           if not r <= limit]
    return rel, inv, bad


def refuse(bad, limit=REL_SE_LIMIT, hint="log longer or excite it more"):
    """Raise `NotIdentifiable` naming the parameters of ``bad`` (`identifiability`) that
    need the same motion, and that motion."""
    if not bad:
        return
    bad = sorted(bad, key=lambda b: (not b[2], -b[1]))  # the least informed motion first
    ch = CHANNELS[bad[0][0]]
    same = [b for b in bad if CHANNELS[b[0]] == ch]
    who = " and ".join(b[0] for b in same)
    rels = [b[1] for b in same]
    if all(b[2] for b in same) or max(rels) > NEVER_EXCITED:
        raise NotIdentifiable(f"{who} not identifiable: {ch.split(' ')[0]} was never excited "
                              f"(relative standard error {_pct(max(rels))})")
    raise NotIdentifiable(f"{who} not identifiable: {ch} excited too little (relative standard "
                          f"error {_pct(max(rels))}, limit {limit:.0%}); {hint}")


def _pct(x):
    return "unbounded" if not math.isfinite(x) else f"{100 * x:.3g}%"


def jacobian(prob, z):
    """Forward-difference Jacobian of the projected residuals at ``z`` (as least_squares')."""
    from scipy.optimize._numdiff import approx_derivative
    f0 = prob(z)
    return approx_derivative(prob, z, method="2-point", rel_step=1e-6, f0=f0), f0


def _pack(p, current):
    parts = [np.log(np.asarray(p, dtype=np.float64))]
    if current is not None:
        parts.append(np.asarray(current, dtype=np.float64))
    return np.concatenate(parts)


def check_identifiable(data, p0, a, substeps, sigma=SIGMA0, fit_current=False, states=None,
                       limit=REL_SE_LIMIT, hint="log longer or excite it more"):
    """Fisher-information check at ``p0``; raises `NotIdentifiable`, returns the relative
    standard errors."""
    prob = _Problem(data, a, substeps, sigma, fit_current, states)
    jac, _ = jacobian(prob, _pack(p0, (0.0, 0.0) if fit_current else None))
    rel, _, bad = identifiability(jac, limit=limit)
    refuse(bad, limit, hint)
    return rel


def fit(data, p0, a, substeps=2, fit_current=False, sigma=None, states=None, check=True,
        max_nfev=100, precheck=None, reweight=True):
    """Fit the plant to ``data`` from the prior ``p0`` (see the module docstring).

    The residual weights start at ``sigma`` (default `SIGMA0`) for a first,
    loosely converged fit; they are then re-estimated from the residuals of
    each channel and the fit repeated from its result until they agree to
    5% (at most three fits).  Without ``reweight``, the first fit is the result
    (its weights ``sigma``, the residuals' RMS reported in ``sigma``): a start for
    `bsrtrack.ident.pem.refine`.

    Raises
    ------
    NotIdentifiable
        With ``check``, a parameter the data cannot determine (at ``p0``,
        unless ``precheck`` is False, and at the result).
    IdentError
        least_squares did not converge, or the model diverges.
    """
    sigma = np.asarray(SIGMA0 if sigma is None else sigma, dtype=np.float64)
    if check if precheck is None else precheck:
        check_identifiable(data, p0, a, substeps, sigma, fit_current, states)
    z = _pack(p0, (0.0, 0.0) if fit_current else None)
    for i in range(3):
        prob = _Problem(data, a, substeps, sigma, fit_current, states)
        res = _solve(prob, z, max_nfev=max_nfev, tol=1e-8 if i else 1e-5)
        z, states = res.x, prob.states
        raw = res.fun.reshape(-1, 3) / prob.w
        new = np.maximum(np.sqrt(np.mean(raw * raw, axis=0)), 1e-9)
        if not reweight:
            break
        if (i and np.allclose(new, sigma, rtol=0.05)) or i == 2:
            break
        sigma = new
    p, cur = prob.unpack(res.x)
    jac, r = jacobian(prob, res.x)
    dof = max(prob.m - prob.n - 6 * data.n_segments, 1)
    s2 = float(r @ r) / dof
    rel, inv, bad = identifiability(jac)
    if check:
        refuse(bad)
    cov = inv * s2
    if not reweight:
        sigma = new
    meat = np.zeros_like(inv)
    for a0, b0 in prob.segment_rows():
        g = jac[a0:b0].T @ r[a0:b0]
        meat += np.outer(g, g)
    cov_r = inv @ meat @ inv * (data.n_segments / max(data.n_segments - 1, 1))
    se_r = np.sqrt(np.diag(cov_r))
    c6 = cov_r[:6, :6]
    corr = c6 / np.outer(se_r[:6], se_r[:6])
    return FitResult(p=p.copy(), current=cur, states=prob.states.copy(), sigma=sigma, cov=cov,
                     cov_robust=cov_r, se_log=np.sqrt(np.diag(cov)), se_log_robust=se_r,
                     corr=corr, rms=np.sqrt(np.mean(raw * raw, axis=0)), nfev=int(res.nfev),
                     status=int(res.status), message=str(res.message), cost=float(res.cost),
                     residuals=raw)


def bootstrap(data, result, a, substeps=2, n=50, seed=0, fit_current=False, progress=None):
    """Block bootstrap over segments: refit on ``n`` resamples (with replacement).

    Each refit starts from ``result`` (its states for the segments drawn)
    with the weights of ``result``.  A refit that fails is counted, not used.

    Returns
    -------
    samples : ndarray, shape (n_ok, 6)
        Estimates of ``p``.
    failed : int
    """
    rng = np.random.default_rng(seed)
    S = data.n_segments
    out, failed = [], 0
    for b in range(n):
        idx = rng.integers(0, S, S)
        prob = _Problem(data.subset(idx), a, substeps, result.sigma, fit_current,
                        result.states[idx])
        try:
            res = _solve(prob, _pack(result.p, result.current if fit_current else None),
                         tol=1e-6)
        except IdentError:
            failed += 1
            continue
        out.append(np.exp(res.x[:6]))
        if progress:
            progress(b + 1)
    return np.asarray(out).reshape(-1, 6), failed


def validate(data, p, a, substeps=2, current=(0.0, 0.0), warmup=1.0, sigma=SIGMA0):
    """Predict held-out segments: fit each one's initial state on its first
    ``warmup`` seconds with ``p`` fixed, then simulate the whole segment.

    Returns
    -------
    dict
        ``rms_xy`` [m] and ``rms_psi`` [rad] after the warm-up, pooled over
        the segments, and per segment; ``traces`` (time, simulated and
        measured poses per segment) for figures.
    """
    m = max(int(round(warmup / data.h)), 5)
    head = Data(data.pose, data.forces, data.t, data.starts, np.minimum(data.lengths, m),
                data.log_index, data.h, data.latency)
    prob = _Problem(head, a, substeps, sigma)
    prob.residuals(np.asarray(p, dtype=np.float64), current)
    se_xy, se_psi, per, sims = [], [], [], []
    for s in range(data.n_segments):
        i0, n = int(data.starts[s]), int(data.lengths[s])
        sim = np.empty((n, 3))
        simulate_poses(np.asarray(p, dtype=np.float64), float(a), prob.states[s].copy(),
                       data.forces[i0:i0 + n], data.h, substeps, float(current[0]),
                       float(current[1]), sim)
        meas = data.pose[i0:i0 + n]
        e = sim[m:] - meas[m:]
        exy = np.hypot(e[:, 0], e[:, 1])
        epsi = np.abs((e[:, 2] + np.pi) % (2 * np.pi) - np.pi)
        se_xy.append(exy ** 2)
        se_psi.append(epsi ** 2)
        per.append({"t0": float(data.t[i0]), "rms_xy": float(np.sqrt(np.mean(exy ** 2))),
                    "rms_psi": float(np.sqrt(np.mean(epsi ** 2)))})
        sims.append((data.t[i0:i0 + n], sim, meas))
    return {"rms_xy": float(np.sqrt(np.mean(np.concatenate(se_xy)))),
            "rms_psi": float(np.sqrt(np.mean(np.concatenate(se_psi)))),
            "segments": per, "warmup": m * data.h, "traces": sims}
