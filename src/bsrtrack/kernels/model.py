"""BSR 3-DOF model (paper eq. 3-4) and its RK4 integrator.

Plant parameter vector ``p`` (see ``bsrtrack.model.BSRParams``)::

    p = [m11, m22, m33, d11, d22, d33]   [kg, kg, kg m^2, kg/s, kg/s, kg m^2/s]
"""

import math

from numba import njit

from .layout import Layout

PLANT = Layout("plant", "m11 m22 m33 d11 d22 d33")
M11, M22, M33, D11, D22, D33 = PLANT.at("m11 m22 m33 d11 d22 d33")
N_PLANT = PLANT.size
#: The plant state ``x`` (the kernels read it by position, ``x[0] .. x[5]``).
STATE = Layout("plant state", "x y psi u v r")


@njit(cache=True, error_model="numpy")
def bsr_deriv(psi, u, v, r, tau_u, tau_v, tau_r, p, vcx, vcy):
    """State derivative of the BSR, eq. (3)-(4), on scalars.

    With an ocean current ``(vcx, vcy)`` [m/s] (inertial, irrotational) the
    body velocities ``u, v`` are taken relative to the water: eq. (4) holds
    for them, and the kinematics add the current, ``eta' = J^T nu + v_c``
    (Fossen's relative-velocity formulation).  With no current this is eq.
    (3)-(4) as printed.

    Parameters
    ----------
    psi, u, v, r : float
        Heading [rad] and body velocities [m/s, m/s, rad/s] (the derivative
        does not depend on x, y).
    tau_u, tau_v, tau_r : float
        Generalised force, control plus disturbance (``tau + tau_d`` of
        eq. 4) [N, N, N m].
    p : ndarray, shape (6,)
        Plant parameters ``[m11, m22, m33, d11, d22, d33]``.
    vcx, vcy : float
        Ocean current in the world frame [m/s].

    Returns
    -------
    tuple of 6 floats
        ``(x', y', psi', u', v', r')``.
    """
    c, s = math.cos(psi), math.sin(psi)
    m11, m22 = p[M11], p[M22]
    return (
        # Kinematics: nu = J(psi) eta_dot, so eta_dot = J(psi)^T nu.
        c * u - s * v + vcx,
        s * u + c * v + vcy,
        r,
        # M nu_dot = tau + tau_d - C(nu) nu - D nu.
        (tau_u + m22 * v * r - p[D11] * u) / m11,
        (tau_v - m11 * u * r - p[D22] * v) / m22,
        (tau_r - (m22 - m11) * u * v - p[D33] * r) / p[M33],
    )


@njit(cache=True, error_model="numpy")
def bsr_rhs(x, tau, p, out, vcx=0.0, vcy=0.0):
    """Array form of `bsr_deriv`: ``x = [x, y, psi, u, v, r]``, ``tau`` (3,), ``out`` (6,)."""
    d = bsr_deriv(x[2], x[3], x[4], x[5], tau[0], tau[1], tau[2], p, vcx, vcy)
    for i in range(6):
        out[i] = d[i]


@njit(cache=True, error_model="numpy")
def rk4_step(x, tu, tv, tr, p, dt, vcx=0.0, vcy=0.0):
    """Advance ``x`` (6,) in place by one classical Runge-Kutta step of ``dt`` [s].

    The generalised force ``(tu, tv, tr)`` and the current ``(vcx, vcy)`` are
    held over the step (zero-order hold).  The stages live in registers: x
    and y do not enter the derivative.
    """
    psi, u, v, r = x[2], x[3], x[4], x[5]
    h2 = 0.5 * dt
    a = bsr_deriv(psi, u, v, r, tu, tv, tr, p, vcx, vcy)
    b = bsr_deriv(psi + h2 * a[2], u + h2 * a[3], v + h2 * a[4], r + h2 * a[5], tu, tv, tr, p,
                  vcx, vcy)
    c = bsr_deriv(psi + h2 * b[2], u + h2 * b[3], v + h2 * b[4], r + h2 * b[5], tu, tv, tr, p,
                  vcx, vcy)
    d = bsr_deriv(psi + dt * c[2], u + dt * c[3], v + dt * c[4], r + dt * c[5], tu, tv, tr, p,
                  vcx, vcy)
    for i in range(6):
        x[i] += dt / 6.0 * (a[i] + 2.0 * b[i] + 2.0 * c[i] + d[i])
