"""Pieces every tracking controller shares: yaw reference, unwrapping, saturation,
and the allocation that ends every step."""

import math

from numba import njit

from .common import wrap_angle
from .outputs import O_PSI_D, O_SCALE, O_TAU_R, O_TAU_R_DEM, O_TAU_U, O_TAU_U_DEM
from .reference import VXR, VYR, XR, YR
from .thrust import A_ARM, allocate_kernel, wrench_kernel

YAW_AZIMUTH, YAW_LOS = 0, 1


@njit(cache=True, error_model="numpy")
def yaw_reference(mode, kb, x, y, ref, k):
    """Heading to track [rad], wrapped, for row ``k`` of the reference table ``ref``.

    ``YAW_AZIMUTH``: the paper's azimuth ``beta = atan2(e_y, e_x)``.
    ``YAW_LOS``: the line-of-sight blend ``atan2(yr' + kb e_y, xr' + kb e_x)``,
    the azimuth when far from the reference and the path heading when close.
    """
    ex = ref[k, XR] - x
    ey = ref[k, YR] - y
    if mode == YAW_LOS:
        return math.atan2(ref[k, VYR] + kb * ey, ref[k, VXR] + kb * ex)
    return math.atan2(ey, ex)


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
