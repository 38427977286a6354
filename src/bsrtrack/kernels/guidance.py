"""Pieces every tracking controller shares: yaw reference, unwrapping, saturation."""

import math

from numba import njit

from .common import wrap_angle
from .reference import VXR, VYR, XR, YR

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
