"""Pieces every tracking controller shares: yaw reference, unwrapping, saturation,
and the allocation that ends every step."""

import math

from numba import njit

from .common import wrap_angle
from .outputs import O_PSI_D, O_SCALE, O_TAU_R, O_TAU_R_DEM, O_TAU_U, O_TAU_U_DEM
from .reference import AXR, AYR, VXR, VYR, XR, YR
from .thrust import A_ARM, allocate_kernel, wrench_kernel

YAW_AZIMUTH, YAW_LOS = 0, 1
#: [m/s] speed through the water below which `water_course_rate` stops growing
#: (at rest the direction of the velocity is undefined).
W_REST = 0.003


@njit(cache=True, error_model="numpy")
def yaw_reference(mode, kb, x, y, ref, k, cx=0.0, cy=0.0):
    """Heading to track [rad], wrapped, for row ``k`` of the reference table ``ref``.

    ``YAW_AZIMUTH``: the paper's azimuth ``beta = atan2(e_y, e_x)``.
    ``YAW_LOS``: the line-of-sight blend ``atan2(yr' + kb e_y, xr' + kb e_x)``,
    the azimuth when far from the reference and the path heading when close.
    With a current estimate ``(cx, cy)`` [m/s] (world frame) the LOS blend is
    the direction of the velocity through the water that gives it,
    ``W = v_r + kb e - v_c``: ``atan2(W_y, W_x)`` (the azimuth ignores it).
    """
    ex = ref[k, XR] - x
    ey = ref[k, YR] - y
    if mode == YAW_LOS:
        return math.atan2(ref[k, VYR] + kb * ey - cy, ref[k, VXR] + kb * ex - cx)
    return math.atan2(ey, ex)


@njit(cache=True, error_model="numpy")
def water_course_rate(ref, k, cx, cy, dcx, dcy):
    """Rate [rad/s] at which the course through the water on the path turns.

    On the path the robot must move through the water with ``W = v_r - v_c``
    (reference velocity minus current estimate ``(cx, cy)`` [m/s]), so
    ``W' = a_r - v_c'`` (``(dcx, dcy)`` the estimate's rate [m/s^2]) and the
    direction of ``W`` turns at ``(W_x W_y' - W_y W_x') / max(|W|^2, W_REST^2)``.
    With no current this is the path heading rate ``(x_r' y_r'' - y_r' x_r'')
    / |v_r|^2`` (for ``|v_r| >= W_REST``); the LOS
    correction's own rate is left to the yaw feedback (off the path ``v_r +
    kb e - v_c`` can pass near zero, where its direction's rate is
    meaningless).
    """
    wx = ref[k, VXR] - cx
    wy = ref[k, VYR] - cy
    dwx = ref[k, AXR] - dcx
    dwy = ref[k, AYR] - dcy
    return (wx * dwy - wy * dwx) / max(wx * wx + wy * wy, W_REST * W_REST)


@njit(cache=True, error_model="numpy")
def current_observe(cx, cy, ef, vx, vy, psi, r, gain, c_max, sway_time, tf, h):
    """One step of the current observer; returns ``(cx, cy, ef)``.

    Through the water the robot moves along its heading but for a small
    sway: ``v_w = -(m11/d22) u_w r`` at quasi-steady state (eq. 4, sway row
    with ``v' = 0``; ``sway_time = m11/d22`` [s]).  The ground velocity
    ``v = (vx, vy)`` [m/s] (the X/Y ESOs' ``z2``) minus the current estimate
    ``c = (cx, cy)`` [m/s] gives ``u_w, v_w`` in the body frame (heading
    ``psi`` [rad], yaw rate ``r`` [rad/s]); the part of ``v_w`` the model
    does not explain, low-passed with time constant ``tf`` [s] into ``ef``
    [m/s], is current along the normal ``n = (-sin psi, cos psi)``:

        ef <- ef + h / (tf + h) (v_w + sway_time u_w r - ef)
        c  <- c + h gain ef n

    a gradient observer (``gain`` [1/s]) of the current's normal component;
    as the heading turns every direction is observed.  The estimate is
    then kept within ``|c| <= c_max`` [m/s].  ``h``: the step [s].
    """
    c, s = math.cos(psi), math.sin(psi)
    wx, wy = vx - cx, vy - cy
    u_w = c * wx + s * wy
    v_w = -s * wx + c * wy
    ef += h / (tf + h) * (v_w + sway_time * u_w * r - ef)
    cx -= h * gain * ef * s
    cy += h * gain * ef * c
    norm = math.sqrt(cx * cx + cy * cy)
    if norm > c_max:
        cx *= c_max / norm
        cy *= c_max / norm
    return cx, cy, ef


@njit(cache=True, error_model="numpy")
def unwrap(st, last, acc, angle):
    """Continuous version of ``angle``: ``st[acc]`` += wrapped change since ``st[last]``."""
    st[acc] += wrap_angle(angle - st[last])
    st[last] = angle
    return st[acc]


@njit(cache=True, error_model="numpy")
def unwrap_reset(st, last, acc, angle, near):
    """Start unwrapping ``angle`` on the branch nearest ``near``."""
    st[last] = angle
    st[acc] = near + wrap_angle(angle - near)


@njit(cache=True, error_model="numpy")
def sat(x):
    """Unit saturation: ``x`` clipped to [-1, 1]."""
    return min(max(x, -1.0), 1.0)


@njit(cache=True, error_model="numpy")
def filtered_rate(prev, meas, est, h, tf):
    """First-order filtered finite difference: a rate estimate from samples.

    ``est += h / (tf + h) * ((meas - prev) / h - est)``; ``tf = 0`` is the
    plain difference.
    """
    return est + h / (tf + h) * ((meas - prev) / h - est)


@njit(cache=True, error_model="numpy", inline="always")
def allocate_outputs(tau_x, tau_y, tau_r, psi, psi_d, q, out):
    """The end of every controller step: eq. (16), the allocator, the outputs.

    Combines the inertial forces ``tau_x, tau_y`` [N] into the surge force
    ``tau_u = tau_x cos psi + tau_y sin psi`` (eq. 16), allocates it with
    the yaw moment ``tau_r`` [N m] (eq. 5-8) into ``out[0:4]``, and writes
    the demanded and delivered wrench, the allocator's scale and the yaw
    reference ``psi_d`` [rad].  Returns the delivered ``(tau_u, tau_r)``.
    """
    tau_u = tau_x * math.cos(psi) + tau_y * math.sin(psi)  # eq. 16
    scale = allocate_kernel(tau_u, tau_r, q, out)  # writes out[0:4]
    tu, tr = wrench_kernel(out, q[A_ARM])
    out[O_TAU_U_DEM], out[O_TAU_R_DEM], out[O_TAU_U], out[O_TAU_R] = tau_u, tau_r, tu, tr
    out[O_SCALE] = scale
    out[O_PSI_D] = psi_d
    return tu, tr
