"""Extended Kalman filter of the NMPC: pose, body velocities and constant disturbances.

State ``z = [x, y, psi, u, v, r, d_u, d_v, d_r]``: the plant state (eq. 3-4)
and body-frame disturbance forces ``d`` [N, N, N m] held constant (a random
walk).  Prediction: one RK4 step of the nominal model (``model.rk4_step``,
the plant's own kernel) over the control period with the propeller forces
applied over it, wrench by eq. (5), and ``d`` added to it.  Correction with
the camera pose; the heading innovation is wrapped to (-pi, pi].

The Jacobian of the prediction is taken by central differences of that same
kernel (``x`` and ``y`` do not enter the derivative: their columns are the
identity), so the filter has no second copy of the model.  Both NMPC
solvers use it: the compiled ``kernels.nmpc`` and ``bsrtrack.nmpc``.
"""

import math

from numba import njit

from .model import rk4_step
from .thrust import wrench_kernel

NZ = 9
#: Relative step of the central differences (a step of ``FD_STEP * (1 + |z_i|)``).
FD_STEP = 1e-6


@njit(cache=True, error_model="numpy")
def predict_state(z, tau_u, tau_r, p, h, out):
    """``out[:9]`` = ``z`` advanced by one RK4 step of ``h`` [s] with the control
    wrench ``(tau_u, tau_r)`` plus the disturbance ``z[6:9]`` held."""
    for i in range(NZ):
        out[i] = z[i]
    rk4_step(out[:6], tau_u + z[6], z[7], tau_r + z[8], p, h)


@njit(cache=True, error_model="numpy")
def predict_jacobian(z, tau_u, tau_r, p, h, F, tmp):
    """``F`` (9, 9): Jacobian of `predict_state` in ``z``, by central differences
    (``tmp``: 36 slots of scratch)."""
    zp, zm, op, om = tmp[0:9], tmp[9:18], tmp[18:27], tmp[27:36]
    for i in range(NZ):
        for j in range(NZ):
            F[i, j] = 0.0
    F[0, 0] = F[1, 1] = 1.0  # x, y do not enter the model
    for j in range(2, NZ):
        for i in range(NZ):
            zp[i] = z[i]
            zm[i] = z[i]
        e = FD_STEP * (1.0 + abs(z[j]))
        zp[j] += e
        zm[j] -= e
        predict_state(zp, tau_u, tau_r, p, h, op)
        predict_state(zm, tau_u, tau_r, p, h, om)
        for i in range(NZ):
            F[i, j] = (op[i] - om[i]) / (zp[j] - zm[j])


@njit(cache=True, error_model="numpy")
def ekf_reset(z, P, x, y, psi):
    """Start at rest at the pose, no disturbance, with the prior spread the filter assumes."""
    for i in range(NZ):
        z[i] = 0.0
        for j in range(NZ):
            P[i, j] = 0.0
    z[0], z[1], z[2] = x, y, psi
    prior = (1e-4, 1e-4, 1e-4, 1e-2, 1e-2, 1e-3, 1e-2, 1e-2, 1e-4)
    for i in range(NZ):
        P[i, i] = prior[i]


#: Scratch slots `ekf_update` needs.
EKF_SCRATCH = 3 * NZ * NZ + 2 * NZ + 36 + 3 * NZ + 24


@njit(cache=True, error_model="numpy")
def ekf_update(z, P, x, y, psi, forces, a, p, h, qdiag, rdiag, scratch):
    """One period: predict with ``forces`` (4,) [N] applied over it, correct with the pose.

    Parameters
    ----------
    z : ndarray, shape (9,)
        Estimate, updated in place.
    P : ndarray, shape (9, 9)
        Covariance, updated in place (kept symmetric).
    x, y, psi : float
        Camera pose [m, m, rad] (``psi`` continuous or wrapped: the
        innovation is wrapped).
    forces : ndarray, shape (>= 4,)
        Propeller forces applied over the period [N].
    a : float
        Moment arm [m] (eq. 5).
    p : ndarray, shape (6,)
        Nominal plant parameters (``model.PLANT``).
    h : float
        Period [s].
    qdiag : ndarray, shape (9,)
        Process noise per period (variances).
    rdiag : ndarray, shape (3,)
        Camera noise (variances of x, y, psi).
    scratch : ndarray, shape (>= EKF_SCRATCH,)
        Work space (nothing is allocated: the filter runs in the closed loop).

    Returns
    -------
    bool
        False when the innovation covariance is not positive definite or
        the result is not finite (the estimate is then left as predicted,
        uncorrected).
    """
    n2 = NZ * NZ
    F = scratch[0:n2].reshape((NZ, NZ))
    Pn = scratch[n2:2 * n2].reshape((NZ, NZ))
    T = scratch[2 * n2:3 * n2].reshape((NZ, NZ))
    o = 3 * n2
    zn = scratch[o:o + NZ]
    zc = scratch[o + NZ:o + 2 * NZ]
    fd = scratch[o + 2 * NZ:o + 2 * NZ + 36]
    o += 2 * NZ + 36
    K = scratch[o:o + 3 * NZ].reshape((NZ, 3))
    o += 3 * NZ
    Lc = scratch[o:o + 9].reshape((3, 3))
    innov = scratch[o + 9:o + 12]
    tau_u, tau_r = wrench_kernel(forces, a)
    predict_jacobian(z, tau_u, tau_r, p, h, F, fd)
    predict_state(z, tau_u, tau_r, p, h, zn)
    for i in range(NZ):  # Pn = F P F^T + Q
        for j in range(NZ):
            s = 0.0
            for m in range(NZ):
                s += F[i, m] * P[m, j]
            T[i, j] = s
    for i in range(NZ):
        for j in range(NZ):
            s = 0.0
            for m in range(NZ):
                s += T[i, m] * F[j, m]
            Pn[i, j] = s
        Pn[i, i] += qdiag[i]
    innov[0], innov[1] = x - zn[0], y - zn[1]
    dpsi = psi - zn[2]
    innov[2] = dpsi - 2.0 * math.pi * math.floor((dpsi + math.pi) / (2.0 * math.pi))
    # S = Pn[:3, :3] + R by Cholesky; K = Pn[:, :3] S^-1 row by row.
    ok = True
    for i in range(3):
        for j in range(i + 1):
            s = Pn[i, j] + (rdiag[i] if i == j else 0.0)
            for m in range(j):
                s -= Lc[i, m] * Lc[j, m]
            if i == j:
                if not s > 0.0:
                    ok = False
                    break
                Lc[i, i] = math.sqrt(s)
            else:
                Lc[i, j] = s / Lc[j, j]
        if not ok:
            break
    if ok:
        for r in range(NZ):
            b0 = Pn[r, 0] / Lc[0, 0]  # forward then back substitution on row r
            b1 = (Pn[r, 1] - Lc[1, 0] * b0) / Lc[1, 1]
            b2 = (Pn[r, 2] - Lc[2, 0] * b0 - Lc[2, 1] * b1) / Lc[2, 2]
            k2 = b2 / Lc[2, 2]
            k1 = (b1 - Lc[2, 1] * k2) / Lc[1, 1]
            k0 = (b0 - Lc[1, 0] * k1 - Lc[2, 0] * k2) / Lc[0, 0]
            K[r, 0], K[r, 1], K[r, 2] = k0, k1, k2
        for i in range(NZ):
            zc[i] = zn[i] + K[i, 0] * innov[0] + K[i, 1] * innov[1] + K[i, 2] * innov[2]
            ok = ok and math.isfinite(zc[i])
            for j in range(NZ):
                T[i, j] = Pn[i, j] - (K[i, 0] * Pn[0, j] + K[i, 1] * Pn[1, j]
                                      + K[i, 2] * Pn[2, j])
                ok = ok and math.isfinite(T[i, j])
    if not ok:
        for i in range(NZ):
            zc[i] = zn[i]
            for j in range(NZ):
                T[i, j] = Pn[i, j]
    for i in range(NZ):
        z[i] = zc[i]
    for i in range(NZ):
        for j in range(NZ):
            P[i, j] = 0.5 * (T[i, j] + T[j, i])
    return ok
