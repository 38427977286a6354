"""BSR 3-DOF model (paper eq. 3-4) and its RK4 integrator.

Plant parameter vector ``p`` (see ``bsrtrack.model.BSRParams``)::

    p = [m11, m22, m33, d11, d22, d33]   [kg, kg, kg m^2, kg/s, kg/s, kg m^2/s]
"""

import math

from numba import njit

M11, M22, M33, D11, D22, D33 = range(6)
N_PLANT = 6


@njit(cache=True)
def bsr_rhs(x, tau, p, out):
    """State derivative of the BSR, eq. (3)-(4).

    Parameters
    ----------
    x : ndarray, shape (6,)
        State ``[x, y, psi, u, v, r]`` [m, m, rad, m/s, m/s, rad/s].
    tau : ndarray, shape (3,)
        Generalised force ``[tau_u, tau_v, tau_r]`` [N, N, N m], control
        plus disturbance (``tau + tau_d`` of eq. 4).
    p : ndarray, shape (6,)
        Plant parameters ``[m11, m22, m33, d11, d22, d33]``.
    out : ndarray, shape (6,)
        Receives ``dx/dt``.
    """
    psi, u, v, r = x[2], x[3], x[4], x[5]
    c, s = math.cos(psi), math.sin(psi)
    # Kinematics: nu = J(psi) eta_dot, so eta_dot = J(psi)^T nu.
    out[0] = c * u - s * v
    out[1] = s * u + c * v
    out[2] = r
    # M nu_dot = tau + tau_d - C(nu) nu - D nu.
    out[3] = (tau[0] + p[M22] * v * r - p[D11] * u) / p[M11]
    out[4] = (tau[1] - p[M11] * u * r - p[D22] * v) / p[M22]
    out[5] = (tau[2] - (p[M22] - p[M11]) * u * v - p[D33] * r) / p[M33]


@njit(cache=True)
def rk4_step(x, tau, p, dt, work):
    """Advance ``x`` in place by one classical Runge-Kutta step of ``dt`` [s].

    ``tau`` is held constant over the step (zero-order hold).  ``work`` is
    scratch space of shape (5, 6).
    """
    k1, k2, k3, k4, xs = work[0], work[1], work[2], work[3], work[4]
    bsr_rhs(x, tau, p, k1)
    for i in range(6):
        xs[i] = x[i] + 0.5 * dt * k1[i]
    bsr_rhs(xs, tau, p, k2)
    for i in range(6):
        xs[i] = x[i] + 0.5 * dt * k2[i]
    bsr_rhs(xs, tau, p, k3)
    for i in range(6):
        xs[i] = x[i] + dt * k3[i]
    bsr_rhs(xs, tau, p, k4)
    for i in range(6):
        x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
