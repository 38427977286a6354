"""Baseline: sliding-mode tracking with a boundary layer (X, Y and yaw channels).

Per channel, with error ``e = ref - meas`` and its rate ``de`` (reference
velocity minus a filtered finite-difference rate of the camera pose), the
sliding variable ``s = de + lam e`` and the law, for X (Y likewise),

    tau_x = m11 (x_r'' + lam de + K sat(s / phi)) + d11 x'

and for yaw ``tau_r = m33 (lam de + K sat(s / phi)) + d33 r``, with the
controller's nominal model ``m11, d11, m33, d33`` (Table I unless the
scenario's ``model`` says otherwise).  The boundary layer ``phi`` replaces
the switching term by a linear one near the surface (no chattering).

Parameters ``cp``: per channel ``[lam, K, phi]`` at ``M_X, M_Y, M_YAW``, then
the model and globals ``M_M11 .. M_LOS_GAIN``.
"""

import math

from numba import njit

from .common import wrap_angle
from .guidance import filtered_rate, sat, unwrap, unwrap_reset, yaw_reference
from .reference import AXR, AYR, VXR, VYR, XR, YR
from .thrust import A_ARM, allocate_kernel, wrench_kernel
from .tracking import O_PSI_D, O_SCALE, O_TAU_R, O_TAU_R_DEM, O_TAU_U, O_TAU_U_DEM

LAM, GAIN, PHI = range(3)
M_X, M_Y, M_YAW = 1, 4, 7
M_M11, M_D11, M_M33, M_D33, M_H, M_TF, M_YAW_MODE, M_LOS_GAIN = range(10, 18)
N_SMC_PARAMS = 18

PREV, RATE = range(2)
S_X, S_Y, S_YAW, S_REF = 0, 2, 4, 6  # S_REF: the yaw reference's difference state
S_PSI_LAST, S_PSI_UNWRAP, S_REF_LAST, S_REF_UNWRAP = 8, 9, 10, 11
N_SMC_STATE = 12


@njit(cache=True, error_model="numpy")
def smc_reset(st, cp, x, y, psi, ref, k):
    """Zero rates; start the differences at the first pose and yaw reference."""
    for i in range(N_SMC_STATE):
        st[i] = 0.0
    st[S_X + PREV], st[S_Y + PREV], st[S_YAW + PREV] = x, y, psi
    st[S_PSI_LAST] = st[S_PSI_UNWRAP] = psi
    target = yaw_reference(cp[M_YAW_MODE], cp[M_LOS_GAIN], x, y, ref, k)
    unwrap_reset(st, S_REF_LAST, S_REF_UNWRAP, target, psi)
    st[S_REF + PREV] = st[S_REF_UNWRAP]


@njit(cache=True, error_model="numpy")
def _rate(st, s, cp, meas):
    st[s + RATE] = filtered_rate(st[s + PREV], meas, st[s + RATE], cp[M_H], cp[M_TF])
    st[s + PREV] = meas
    return st[s + RATE]


@njit(cache=True, error_model="numpy")
def _surface_law(cp, c, e, de, acc):
    lam = cp[c + LAM]
    s = de + lam * e
    return acc + lam * de + cp[c + GAIN] * sat(s / cp[c + PHI])


@njit(cache=True, error_model="numpy")
def smc_step(st, cp, q, x, y, psi, ref, k, out):
    """One control period of the sliding-mode baseline; same outputs as ``adrc_step``."""
    psi_c = unwrap(st, S_PSI_LAST, S_PSI_UNWRAP, psi)
    target = yaw_reference(cp[M_YAW_MODE], cp[M_LOS_GAIN], x, y, ref, k)
    ref_c = unwrap(st, S_REF_LAST, S_REF_UNWRAP, target)
    vx = _rate(st, S_X, cp, x)
    vy = _rate(st, S_Y, cp, y)
    rate = _rate(st, S_YAW, cp, psi_c)
    ref_rate = _rate(st, S_REF, cp, ref_c)
    m11, d11 = cp[M_M11], cp[M_D11]
    tau_x = m11 * _surface_law(cp, M_X, ref[k, XR] - x, ref[k, VXR] - vx, ref[k, AXR]) + d11 * vx
    tau_y = m11 * _surface_law(cp, M_Y, ref[k, YR] - y, ref[k, VYR] - vy, ref[k, AYR]) + d11 * vy
    tau_r = (cp[M_M33] * _surface_law(cp, M_YAW, wrap_angle(ref_c - psi_c), ref_rate - rate, 0.0)
             + cp[M_D33] * rate)
    c, s = math.cos(psi), math.sin(psi)
    tau_u = tau_x * c + tau_y * s  # eq. 16
    scale = allocate_kernel(tau_u, tau_r, q, out)
    tu, tr = wrench_kernel(out, q[A_ARM])
    out[O_TAU_U_DEM], out[O_TAU_R_DEM], out[O_TAU_U], out[O_TAU_R] = tau_u, tau_r, tu, tr
    out[O_SCALE] = scale
    out[O_PSI_D] = target
