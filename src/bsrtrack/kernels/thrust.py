"""Thrust allocation for the H configuration (paper eq. 5-8).

Allocator parameter vector ``q`` (see ``bsrtrack.thrusters.ThrusterParams``)::

    q = [a, f_static, f_min, f_max]   [m, N, N, N]
"""

import math

from numba import njit

from .layout import Layout

THRUSTERS = Layout("thrusters", "a f_static f_min f_max")
A_ARM, F_STATIC, F_MIN, F_MAX = THRUSTERS.at("a f_static f_min f_max")
N_THRUST = THRUSTERS.size


@njit(cache=True, error_model="numpy")
def allocate_kernel(tau_u, tau_r, q, forces):
    """Propeller forces for a demanded surge force and yaw moment.

    Eq. (6) maps ``[f_static, tau_u, tau_r]`` to the four forces.  Each force
    is ``f_static + s_i`` with ``s_i`` one of ``+-(tau_u/4 + tau_r/4a)`` and
    ``+-(tau_u/4 - tau_r/4a)``, so the bounds (7) hold exactly when
    ``|tau_u| + |tau_r/a| <= 4c`` with ``c = min(f_max - f_static,
    f_static - f_min)``; with the paper's symmetric bounds this is eq. (8).
    A demand outside is scaled proportionally onto that boundary.

    Parameters
    ----------
    tau_u, tau_r : float
        Demanded surge force [N] and yaw moment [N m].
    q : ndarray, shape (4,)
        ``[a, f_static, f_min, f_max]``.
    forces : ndarray, shape (>= 4,)
        Receives ``[f1, f2, f3, f4]`` [N] in its first four entries.

    Returns
    -------
    float
        The scale applied to the demand: 1.0 when it was feasible.
    """
    a, fs, fmin, fmax = q[A_ARM], q[F_STATIC], q[F_MIN], q[F_MAX]
    p = 0.25 * tau_u
    s = 0.25 * tau_r / a
    margin = min(fmax - fs, fs - fmin)
    need = abs(p) + abs(s)
    scale = 1.0
    if need > margin:
        scale = margin / need
        if math.isinf(need):
            # An infinite or overflowing demand: saturate along its direction
            # (found at a scale where it is finite; an infinite component
            # takes the whole margin).
            if not (math.isinf(tau_u) or math.isinf(tau_r)):
                p = 0.25 * (tau_u * 2.0**-600)
                s = 0.25 * (tau_r * 2.0**-600) / a
            if math.isinf(p) or math.isinf(s):
                p = math.copysign(1.0, p) if math.isinf(p) else 0.0
                s = math.copysign(1.0, s) if math.isinf(s) else 0.0
            big = max(abs(p), abs(s))
            p, s = p / big, s / big
            shrink = margin / (abs(p) + abs(s))
            p *= shrink
            s *= shrink
        else:
            p *= scale
            s *= scale
    forces[0] = fs - p - s
    forces[1] = fs + p + s
    forces[2] = fs + p - s
    forces[3] = fs - p + s
    # Rounding can leave a force an ulp outside its bound on the boundary.
    for i in range(4):
        forces[i] = min(max(forces[i], fmin), fmax)
    return scale


@njit(cache=True, error_model="numpy")
def wrench_kernel(forces, a):
    """Surge force [N] and yaw moment [N m] of the forces in ``forces[0:4]``, eq. (5)."""
    f1, f2, f3, f4 = forces[0], forces[1], forces[2], forces[3]
    return -f1 + f2 + f3 - f4, (-f1 + f2 - f3 + f4) * a
