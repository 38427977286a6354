"""Prediction-error refinement of the plant with the noise model: an extended Kalman filter.

The output-error fit of `bsrtrack.ident.fit` simulates each segment from the
logged forces and treats what it cannot explain as measurement noise.  On a
robot flown closed loop that is biased: the random forces of eq. (4)
(``tau_d``) move the robot, the controller answers them, so the logged
forces are correlated with the unexplained motion, and the output error's
minimum moves.  The sway inertia m22, seen only through a sub-second lag of
the sway velocity, came out 12.6% off at the median over 20 secret plants
(docs/identify.md).

The prediction-error method removes that bias: with the noise model in the
predictor, the one-step prediction errors (innovations) are white at the
true plant and independent of the inputs whatever the feedback, so their
weighted least squares is consistent in closed loop (Ljung, *System
Identification*, 2nd ed., section 13.4, the direct method).  Here the
predictor is an extended Kalman filter on the simulator's own model:

- the state ``(x, y, psi, u, v, r)`` is advanced by `rk4_step` (eq. 3-4)
  with the logged propeller forces through eq. (5), ``substeps`` steps per
  sample, forces held (as ``simulate`` does);
- the process noise is a random generalised force ``(w_u, w_v, w_r)`` held
  over each sample with standard deviations ``q`` [N, N, N m] (the Table I
  forces are of this kind: uniform, redrawn every period);
- the measurement is the pose ``(x, y, psi)`` with white noise of standard
  deviations ``s`` [m, m, rad], the camera's latency aligned as in
  `bsrtrack.ident.fit.prepare`.

The filter's transition and noise matrices come from forward differences of
eq. (3)-(4) (`bsr_deriv`) at each sample, to second order in the period;
the prediction itself is the full RK4 step.  The plant and the six noise
levels are estimated by maximum likelihood: `refine` alternates the plant,
by least squares on the normalised innovations plus one log-determinant
residual (the whole Gaussian likelihood), and the noise levels, by L-BFGS-B
on the likelihood.  Samples of held-out segments are predicted through
without an update, so they do not inform the fit.
"""

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit, prange

from ..kernels.common import wrap_angle
from ..kernels.model import bsr_deriv, rk4_step
from ..kernels.thrust import wrench_kernel
from . import fit as F

__all__ = ["innovations", "refine", "PemResult", "Q0"]

#: Finite-difference steps of the state (x, y [m], psi [rad], u, v [m/s], r [rad/s]) and of the
#: process-noise force (u, v [N], r [N m]) for the filter's Jacobians.
_DX = np.array([1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6])
_DW = np.array([1e-4, 1e-4, 1e-5])
#: Standard deviations of the filter's initial state about the first segment's estimate.
_P0 = np.array([0.01, 0.01, 0.02, 0.05, 0.05, 0.05])


@njit(cache=True, error_model="numpy")
def _propagate(x, f, p, a, h, substeps, wu, wv, wr, out):
    """``out`` = the state one sample after ``x`` under forces ``f`` plus held noise ``w``."""
    for i in range(6):
        out[i] = x[i]
    tu, tr = wrench_kernel(f, a)
    dt = h / substeps
    for _ in range(substeps):
        rk4_step(out, tu + wu, wv, tr + wr, p, dt, 0.0, 0.0)


@njit(cache=True, error_model="numpy")
def _jacobians(x, tu, tr, p, A, B):
    """Forward-difference Jacobians of eq. (3)-(4) at state ``x``: ``A`` (6, 6) in the state,
    ``B`` (6, 3) in a generalised force ``(tau_u, tau_v, tau_r)`` added to ``(tu, 0, tr)``."""
    f0 = bsr_deriv(x[2], x[3], x[4], x[5], tu, 0.0, tr, p, 0.0, 0.0)
    A[:, 0] = 0.0
    A[:, 1] = 0.0
    for j in range(2, 6):  # x and y do not enter the derivative: their columns are zero
        xj = x[j]
        x[j] = xj + _DX[j]
        f1 = bsr_deriv(x[2], x[3], x[4], x[5], tu, 0.0, tr, p, 0.0, 0.0)
        x[j] = xj
        for i in range(6):
            A[i, j] = (f1[i] - f0[i]) / _DX[j]
    for j in range(3):
        f1 = bsr_deriv(x[2], x[3], x[4], x[5], tu + (_DW[0] if j == 0 else 0.0),
                       _DW[1] if j == 1 else 0.0, tr + (_DW[2] if j == 2 else 0.0), p, 0.0, 0.0)
        for i in range(6):
            B[i, j] = (f1[i] - f0[i]) / _DW[j]


@njit(cache=True, error_model="numpy")
def innovations(p, a, forces, pose, use, runs, x0s, h, substeps, q, s, res, logdet):
    """Normalised innovations of the extended Kalman filter over the logs.

    Parameters
    ----------
    p : ndarray, shape (6,)
        Plant ``[m11, m22, m33, d11, d22, d33]``.
    a : float
        Yaw moment arm [m] of eq. (5).
    forces, pose : ndarray, shape (N, 4), (N, 3)
        Logged forces [N] and latency-aligned, unwrapped poses [m, m, rad].
    use : ndarray of bool, shape (N,)
        Samples whose measurement updates the filter (the others are predicted
        through: held-out segments, dropped remainders).
    runs : ndarray of int, shape (L, 2)
        First sample and length of each log (the filter restarts at each).
    x0s : ndarray, shape (L, 6)
        Initial state of each log's filter.
    h : float
        Sample period [s].
    substeps : int
        RK4 steps per sample.
    q : ndarray, shape (3,)
        Process-noise force standard deviations [N, N, N m], held per sample.
    s : ndarray, shape (3,)
        Measurement noise standard deviations [m, m, rad].
    res : ndarray, shape (N, 3)
        Receives ``L^-1 e`` (``S = L L^T`` the innovation covariance, ``e`` the
        innovation, heading wrapped); zero where ``use`` is False.
    logdet : ndarray, shape (N,)
        Receives ``log det S`` (zero where ``use`` is False).

    Returns
    -------
    bool
        False when the filter's state or covariance became non-finite.
    """
    P = np.empty((6, 6))
    Fm = np.empty((6, 6))
    FP = np.empty((6, 6))
    G = np.empty((6, 3))
    K = np.empty((6, 3))
    Si = np.empty((3, 3))
    e = np.empty(3)
    nxt = np.empty(6)
    A = np.empty((6, 6))
    B = np.empty((6, 3))
    for L in range(runs.shape[0]):
        i0, n = runs[L, 0], runs[L, 1]
        x = x0s[L].copy()
        P[:, :] = 0.0
        for i in range(6):
            P[i, i] = _P0[i] ** 2
        for k in range(i0, i0 + n):
            if use[k]:
                # Update with the pose: H = [I 0], S = P[:3, :3] + diag(s^2) = L L^T.
                s00 = P[0, 0] + s[0] * s[0]
                s11 = P[1, 1] + s[1] * s[1]
                s22 = P[2, 2] + s[2] * s[2]
                s10, s20, s21 = P[1, 0], P[2, 0], P[2, 1]
                l00 = math.sqrt(s00)
                l10 = s10 / l00
                l20 = s20 / l00
                l11 = math.sqrt(s11 - l10 * l10)
                l21 = (s21 - l20 * l10) / l11
                l22 = math.sqrt(s22 - l20 * l20 - l21 * l21)
                e[0] = pose[k, 0] - x[0]
                e[1] = pose[k, 1] - x[1]
                e[2] = wrap_angle(pose[k, 2] - x[2])
                z0 = e[0] / l00
                z1 = (e[1] - l10 * z0) / l11
                z2 = (e[2] - l20 * z0 - l21 * z1) / l22
                res[k, 0], res[k, 1], res[k, 2] = z0, z1, z2
                logdet[k] = 2.0 * (math.log(l00) + math.log(l11) + math.log(l22))
                # S^-1 = L^-T L^-1 from the lower triangle's inverse.
                i00 = 1.0 / l00
                i11 = 1.0 / l11
                i22 = 1.0 / l22
                i10 = -l10 * i00 * i11
                i21 = -l21 * i11 * i22
                i20 = -(l20 * i00 + l21 * i10) * i22
                Si[0, 0] = i00 * i00 + i10 * i10 + i20 * i20
                Si[1, 1] = i11 * i11 + i21 * i21
                Si[2, 2] = i22 * i22
                Si[1, 0] = Si[0, 1] = i10 * i11 + i20 * i21
                Si[2, 0] = Si[0, 2] = i20 * i22
                Si[2, 1] = Si[1, 2] = i21 * i22
                for i in range(6):
                    for j in range(3):
                        K[i, j] = P[i, 0] * Si[0, j] + P[i, 1] * Si[1, j] + P[i, 2] * Si[2, j]
                for i in range(6):
                    x[i] += K[i, 0] * e[0] + K[i, 1] * e[1] + K[i, 2] * e[2]
                # P -= K P[:3, :] (K H P), written into FP first: P is read on the right.
                for i in range(6):
                    for j in range(6):
                        FP[i, j] = P[i, j] - (K[i, 0] * P[0, j] + K[i, 1] * P[1, j]
                                              + K[i, 2] * P[2, j])
                for i in range(6):
                    for j in range(i, 6):
                        P[i, j] = P[j, i] = 0.5 * (FP[i, j] + FP[j, i])
            else:
                res[k, 0] = res[k, 1] = res[k, 2] = 0.0
                logdet[k] = 0.0
            # Predict: x+ = f(x, u) (the RK4 of eq. 3-4), P+ = F P F^T + G G^T with
            # F = I + h A + (h A)^2 / 2 and G = h (I + h A / 2) B q, A and B forward
            # differences of eq. (3)-(4) at the period's start (the gain needs them to
            # second order in h; the prediction itself is the full RK4 step).
            _propagate(x, forces[k], p, a, h, substeps, 0.0, 0.0, 0.0, nxt)
            tu, tr = wrench_kernel(forces[k], a)
            _jacobians(x, tu, tr, p, A, B)
            for i in range(6):
                for j in range(6):
                    acc = 0.0
                    for m in range(6):
                        acc += A[i, m] * A[m, j]
                    Fm[i, j] = (1.0 if i == j else 0.0) + h * A[i, j] + 0.5 * h * h * acc
            for i in range(6):
                for j in range(3):
                    acc = B[i, j]
                    for m in range(6):
                        acc += 0.5 * h * A[i, m] * B[m, j]
                    G[i, j] = h * acc * q[j]
            for i in range(6):
                for j in range(6):
                    acc = 0.0
                    for m in range(6):
                        acc += Fm[i, m] * P[m, j]
                    FP[i, j] = acc
            for i in range(6):
                for j in range(i, 6):
                    acc = G[i, 0] * G[j, 0] + G[i, 1] * G[j, 1] + G[i, 2] * G[j, 2]
                    for m in range(6):
                        acc += FP[i, m] * Fm[j, m]
                    P[i, j] = P[j, i] = acc
            x[:] = nxt
            if not (math.isfinite(x[0]) and math.isfinite(x[1]) and abs(x[3]) < 1e3
                    and abs(x[4]) < 1e3 and abs(x[5]) < 1e3 and math.isfinite(P[0, 0])):
                return False
    return True


@njit(cache=True, error_model="numpy", parallel=True)
def _batch(ps, qs, ss, a, forces, pose, use, runs, x0s, h, substeps, res, logdet, ok):
    """`innovations` for each row of ``ps``, ``qs``, ``ss`` (one thread each): the
    finite-difference Jacobians and gradients run in parallel."""
    for b in prange(ps.shape[0]):
        ok[b] = innovations(ps[b], a, forces, pose, use, runs, x0s, h, substeps, qs[b], ss[b],
                            res[b], logdet[b])


#: Constant under the square root of the log-determinant residual: far above how much the
#: sum of log det S moves over a fit (tens), so the root stays real and its square exact.
LOGDET_SLACK = 1e5


class _Filter:
    """The filter over ``data``'s samples; updates only on the segments ``train``."""

    def __init__(self, data, train, a, substeps):
        self.d = data
        self.a = float(a)
        self.substeps = int(substeps)
        n = len(data.t)
        self.use = np.zeros(n, dtype=np.bool_)
        for s in train:
            i0, m = int(data.starts[s]), int(data.lengths[s])
            self.use[i0:i0 + m] = True
        runs, first = [], []
        for j in np.unique(data.log_index):
            segs = np.flatnonzero(data.log_index == j)
            i0 = int(data.starts[segs].min())
            i1 = int((data.starts[segs] + data.lengths[segs]).max())
            runs.append((i0, i1 - i0))
            first.append(int(segs[np.argmin(data.starts[segs])]))
        self.runs = np.asarray(runs, dtype=np.int64)
        self.x0s = np.ascontiguousarray(F.initial_states(data.subset(first)))
        self.res = np.empty((n, 3))
        self.logdet = np.empty(n)
        # Weight of each training sample's residuals (a block bootstrap's sqrt(count)).
        self.wt = np.ones(int(self.use.sum()))
        # The log-determinant terms enter the least squares as one residual,
        # sqrt(sum w^2 (logdet - logdet0) + LOGDET_SLACK), whose square is the
        # likelihood's sum of log det S up to a constant (see `_plant_step`).
        self.ld0 = np.zeros(int(self.use.sum()))
        # Rows of the residual vector per training segment (for the robust covariance).
        idx = np.cumsum(self.use) - 1
        self.blocks = [(3 * int(idx[data.starts[s]]),
                        3 * int(idx[data.starts[s] + data.lengths[s] - 1] + 1)) for s in train]

    def batch(self, ps, qs, ss):
        """Normalised innovations (B, n_used * 3) and log-likelihoods (B,) of B parameter
        sets at once (inf / 1e6 where the filter diverged)."""
        ps, qs, ss = (np.ascontiguousarray(np.atleast_2d(v), dtype=np.float64)
                      for v in (ps, qs, ss))
        nb, n = ps.shape[0], len(self.use)
        res = np.empty((nb, n, 3))
        ld = np.empty((nb, n))
        ok = np.zeros(nb, dtype=np.bool_)
        _batch(ps, qs, ss, self.a, self.d.forces, self.d.pose, self.use, self.runs, self.x0s,
               self.d.h, self.substeps, res, ld, ok)
        w2 = self.wt * self.wt
        r = (res[:, self.use] * self.wt[None, :, None]).reshape(nb, -1)
        lds = ld[:, self.use]
        nll = 0.5 * (np.sum(r * r, axis=1) + lds @ w2)
        extra = np.sqrt(np.maximum((lds - self.ld0) @ w2 + LOGDET_SLACK, 0.0))
        r = np.concatenate([r, extra[:, None]], axis=1)
        r[~ok] = 1e6
        nll[~ok] = np.inf
        return r, nll

    def run(self, p, q, s):
        ok = innovations(np.asarray(p, dtype=np.float64), self.a, self.d.forces, self.d.pose,
                         self.use, self.runs, self.x0s, self.d.h, self.substeps,
                         np.asarray(q, dtype=np.float64), np.asarray(s, dtype=np.float64),
                         self.res, self.logdet)
        return ok

    def anchor(self, p, q, s):
        """Take the log-determinants at ``(p, q, s)`` as the reference of the extra residual."""
        if self.run(p, q, s):
            self.ld0 = self.logdet[self.use].copy()

    def residuals(self, p, q, s):
        """Weighted normalised innovations of the training samples, then the log-determinant
        residual: ``0.5 |.|^2`` is the negative log-likelihood up to a constant."""
        if not self.run(p, q, s):
            return np.full(3 * int(self.use.sum()) + 1, 1e6)
        r = (self.res[self.use] * self.wt[:, None]).ravel()
        ld = (self.logdet[self.use] - self.ld0) @ (self.wt * self.wt)
        return np.append(r, math.sqrt(max(ld + LOGDET_SLACK, 0.0)))

    def nll(self, p, q, s):
        """Negative Gaussian log-likelihood of the innovations (constants dropped)."""
        if not self.run(p, q, s):
            return np.inf
        r = self.res[self.use]
        return 0.5 * float(np.sum(r * r) + np.sum(self.logdet[self.use]))


def _jac(flt, z, q, s):
    """Forward differences of the residuals in ``log p``, the six columns in parallel."""
    step = 1e-6 * np.maximum(1.0, np.abs(z))
    zs = np.vstack([z, z + np.diag(step)])
    r, _ = flt.batch(np.exp(zs), np.tile(q, (7, 1)), np.tile(s, (7, 1)))
    return ((r[1:] - r[0]) / step[:, None]).T


def _plant_step(flt, z, q, s, tol=1e-10):
    """least_squares (trust region reflective) over ``log p`` with the noise levels fixed;
    a failed solve raises `IdentError`.

    Its residuals (`_Filter.residuals`) are the normalised innovations and one
    log-determinant term, so it minimises the full negative log-likelihood.
    Without that term the fit would lower the masses: a lighter robot is
    pushed further by the same random force, so the filter's predicted
    covariance ``S`` grows and every normalised innovation shrinks (on the
    secret plants m11, m22 and d22 came out 1-9% low).
    """
    from scipy.optimize import least_squares
    flt.anchor(np.exp(z), q, s)
    res = least_squares(lambda zz: flt.residuals(np.exp(zz), q, s), z, method="trf",
                        jac=lambda zz: _jac(flt, zz, q, s), ftol=tol, xtol=tol, gtol=tol,
                        max_nfev=60)
    if res.status <= 0 or not np.all(np.isfinite(res.x)):
        raise F.IdentError(f"the prediction-error fit did not converge (status {res.status}: "
                           f"{res.message})")
    return res


@dataclass
class PemResult:
    """The prediction-error fit.

    Attributes
    ----------
    p : ndarray, shape (6,)
        Estimates ``[m11, m22, m33, d11, d22, d33]``.
    q : ndarray, shape (3,)
        Process-noise force standard deviations [N, N, N m] per sample.
    s : ndarray, shape (3,)
        Measurement noise standard deviations [m, m, rad].
    cov, cov_robust : ndarray, shape (6, 6)
        Covariance of ``log p``: ``(J^T J)^-1`` of the normalised innovations
        (white, as they are at the true plant and noise model), and the
        cluster-robust sandwich over the training segments.
    se_log, se_log_robust : ndarray, shape (6,)
    corr : ndarray, shape (6, 6)
        From ``cov_robust``.
    nll : float
        Negative log-likelihood at the estimate (constants dropped).
    nfev : int
        Filter runs used.
    status, message :
        least_squares' report of the last plant step (status > 0: converged).
    rounds : int
        Plant / noise alternations.
    whiteness : float
        Lag-1 autocorrelation of the normalised innovations, largest over the
        three channels (near 0 when the model and noise model fit).
    residuals : ndarray, shape (n, 3)
        The normalised innovations of the training samples.
    """

    p: np.ndarray
    q: np.ndarray
    s: np.ndarray
    cov: np.ndarray
    cov_robust: np.ndarray
    se_log: np.ndarray
    se_log_robust: np.ndarray
    corr: np.ndarray
    nll: float
    nfev: int
    status: int
    message: str
    rounds: int
    whiteness: float
    residuals: np.ndarray = field(repr=False, default=None)

    @classmethod
    def start(cls, p, q, s):
        """A plant and noise levels only (no fit), for `latency_costs`."""
        nan = np.full((6, 6), np.nan)
        return cls(p=np.asarray(p, float), q=np.asarray(q, float), s=np.asarray(s, float),
                   cov=nan, cov_robust=nan, se_log=nan[0], se_log_robust=nan[0], corr=nan,
                   nll=np.nan, nfev=0, status=0, message="not fitted", rounds=0,
                   whiteness=np.nan)


#: Process-noise standard deviations [N, N, N m] the noise search starts from (the Table I
#: random forces, uniform of widths 0.1 N, 0.1 N and 0.008 N m, have 0.029 N, 0.029 N and
#: 0.0023 N m).
Q0 = (0.03, 0.03, 0.0025)


def refine(data, train, p0, a, substeps, sigma0, q0=Q0, rounds=4, tol=0.01):
    """Prediction-error fit of the plant and the noise levels from ``p0`` (see the module).

    Alternates the plant, by `scipy.optimize.least_squares` on the normalised
    innovations with the noise levels fixed, and the six noise levels (``log q``,
    ``log s``), by `scipy.optimize.minimize` (L-BFGS-B) of the negative
    log-likelihood with the plant fixed; it ends with a plant step, after
    ``rounds`` of them or once a noise step moved every level by less than
    ``tol`` (relative).

    Parameters
    ----------
    data : bsrtrack.ident.fit.Data
        All segments (the filter runs through the held-out ones without updates).
    train : array of int
        The segments that update the filter and enter the cost.
    p0 : ndarray, shape (6,)
        Starting plant (the output-error estimate).
    sigma0 : array, shape (3,)
        Starting measurement noise levels [m, m, rad] (the output-error residuals'
        RMS, an upper bound).

    Raises
    ------
    bsrtrack.ident.fit.IdentError
        A solver failed or returned a non-finite value, or the filter diverged at the
        estimate.
    """
    from scipy.optimize import minimize
    flt = _Filter(data, np.asarray(train, dtype=np.int64), a, substeps)
    q = np.asarray(q0, dtype=np.float64).copy()
    s = np.asarray(sigma0, dtype=np.float64).copy()
    z = np.log(np.asarray(p0, dtype=np.float64))
    nfev = 0

    def nll_grad(w, p):
        """Negative log-likelihood and its forward-difference gradient in ``log (q, s)``."""
        step = 1e-5
        ws = np.vstack([w, w + step * np.eye(6)])
        _, nll = flt.batch(np.tile(p, (7, 1)), np.exp(ws[:, :3]), np.exp(ws[:, 3:]))
        if not np.all(np.isfinite(nll)):
            return np.inf, np.zeros(6)
        return nll[0], (nll[1:] - nll[0]) / step

    moved = np.inf
    for k in range(1, rounds + 1):
        res = _plant_step(flt, z, q, s)
        nfev += res.nfev + 7 * res.njev
        z = res.x
        p = np.exp(z)
        if k == rounds or moved < tol:
            break
        w0 = np.log(np.concatenate([q, s]))
        opt = minimize(nll_grad, w0, args=(p,), jac=True, method="L-BFGS-B",
                       options={"maxiter": 60, "ftol": 1e-8})
        nfev += 7 * opt.nfev
        if not (np.all(np.isfinite(opt.x)) and math.isfinite(opt.fun)):
            raise F.IdentError(f"the noise levels' likelihood did not converge ({opt.message})")
        moved = np.max(np.abs(opt.x - w0))
        q, s = np.exp(opt.x[:3]), np.exp(opt.x[3:])
    r0 = flt.residuals(p, q, s)
    if np.any(np.abs(r0) >= 1e6):
        raise F.IdentError("the Kalman filter diverges at the prediction-error estimate")
    # The covariance from the innovations alone (the log-determinant row left out).
    jac = _jac(flt, z, q, s)[:-1]
    r0 = r0[:-1]
    nfev += 8
    A = jac.T @ jac
    inv = np.linalg.inv(A)
    s2 = float(r0 @ r0) / max(r0.size - 6, 1)
    cov = inv * s2
    meat = np.zeros_like(A)
    for b0, b1 in flt.blocks:
        g = jac[b0:b1].T @ r0[b0:b1]
        meat += np.outer(g, g)
    nb = len(flt.blocks)
    cov_r = inv @ meat @ inv * (nb / max(nb - 1, 1))
    se_r = np.sqrt(np.diag(cov_r))
    rr = r0.reshape(-1, 3)
    white = max(abs(float(np.corrcoef(rr[:-1, i], rr[1:, i])[0, 1])) for i in range(3))
    return PemResult(p=p, q=q, s=s, cov=cov, cov_robust=cov_r, se_log=np.sqrt(np.diag(cov)),
                     se_log_robust=se_r, corr=cov_r / np.outer(se_r, se_r),
                     nll=flt.nll(p, q, s), nfev=nfev, status=int(res.status),
                     message=str(res.message), rounds=k, whiteness=white, residuals=rr)


def bootstrap(data, train, result, a, substeps, n=20, seed=0, progress=None):
    """Block bootstrap over the training segments: refit the plant (noise levels fixed at
    ``result``'s) with each segment's innovations weighted by how often it was drawn.

    Every segment still updates the filter (a segment drawn 0 times is tracked
    through, not counted), so the resample keeps the log's continuity.

    Returns
    -------
    samples : ndarray, shape (n_ok, 6)
    failed : int
    """
    rng = np.random.default_rng(seed)
    train = np.asarray(train, dtype=np.int64)
    flt = _Filter(data, train, a, substeps)
    sizes = [(b1 - b0) // 3 for b0, b1 in flt.blocks]
    out, failed = [], 0
    for b in range(n):
        counts = np.bincount(rng.integers(0, len(train), len(train)), minlength=len(train))
        flt.wt = np.repeat(np.sqrt(counts.astype(float)), sizes)
        try:
            res = _plant_step(flt, np.log(result.p), result.q, result.s, tol=1e-6)
        except F.IdentError:
            failed += 1
            continue
        out.append(np.exp(res.x))
        if progress:
            progress(b + 1)
    return np.asarray(out).reshape(-1, 6), failed


def latency_costs(logs, h, segment, train, result, a, substeps, max_latency):
    """Negative log-likelihood of ``result`` (plant and noise levels) at each camera latency
    0..``max_latency``, on the same samples for every latency (each log cut so that its
    aligned length is the same)."""
    from .logs import Log
    costs = []
    for d in range(max_latency + 1):
        cut = [Log(lg.name, lg.t[:len(lg.t) - max_latency + d],
                   lg.pose[:len(lg.t) - max_latency + d],
                   lg.forces[:len(lg.t) - max_latency + d], lg.kind) for lg in logs]
        data = F.prepare(cut, h, segment, d)
        keep = np.asarray(train, dtype=np.int64)
        keep = keep[keep < data.n_segments]
        costs.append(_Filter(data, keep, a, substeps).nll(result.p, result.q, result.s))
    return costs
