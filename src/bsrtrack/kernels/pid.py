"""Baseline: PID tracking in the paper's structure (X, Y and yaw channels).

X and Y PIDs give inertial forces ``tau_x, tau_y`` combined into the surge
force by eq. (16); a yaw PID tracks the azimuth or LOS heading.  Derivative
terms act on the error rate: the reference velocity (for yaw, a filtered
difference of the yaw reference) minus a filtered finite-difference rate of
the camera pose.  Anti-windup: the integrators stop while the allocator
is scaling the demand, and are clamped to ``i_limit``.

Parameters ``cp`` (``cp[0]`` the type): per channel ``[kp, ki, kd, i_limit]``
at ``P_X, P_Y, P_YAW``, then the globals ``P_H .. P_LOS_GAIN``.
"""

import math

from numba import njit

from .common import wrap_angle
from .guidance import filtered_rate, unwrap, unwrap_reset, yaw_reference
from .reference import VXR, VYR, XR, YR
from .thrust import A_ARM, allocate_kernel, wrench_kernel
from .tracking import O_PSI_D, O_SCALE, O_TAU_R, O_TAU_R_DEM, O_TAU_U, O_TAU_U_DEM

KP, KI, KD, ILIM = range(4)
P_X, P_Y, P_YAW = 1, 5, 9
P_H, P_TF, P_YAW_MODE, P_LOS_GAIN = 13, 14, 15, 16
N_PID_PARAMS = 17

# State: per channel [integral, previous measurement, rate estimate].
INTEG, PREV, RATE = range(3)
S_X, S_Y, S_YAW = 0, 3, 6
S_PSI_LAST, S_PSI_UNWRAP, S_REF_LAST, S_REF_UNWRAP, S_SCALE = 9, 10, 11, 12, 13
S_REF_PREV, S_REF_RATE = 14, 15  # the yaw reference's rate estimate
N_PID_STATE = 16


@njit(cache=True, error_model="numpy")
def pid_reset(st, cp, x, y, psi, ref, k):
    """Zero integrals and rates; start the differences at the first pose."""
    for i in range(N_PID_STATE):
        st[i] = 0.0
    st[S_X + PREV], st[S_Y + PREV], st[S_YAW + PREV] = x, y, psi
    st[S_PSI_LAST] = st[S_PSI_UNWRAP] = psi
    target = yaw_reference(cp[P_YAW_MODE], cp[P_LOS_GAIN], x, y, ref, k)
    unwrap_reset(st, S_REF_LAST, S_REF_UNWRAP, target, psi)
    st[S_REF_PREV] = st[S_REF_UNWRAP]
    st[S_SCALE] = 1.0


@njit(cache=True, error_model="numpy")
def _pid(st, s, cp, c, e, de, meas, integrate):
    h = cp[P_H]
    st[s + RATE] = filtered_rate(st[s + PREV], meas, st[s + RATE], h, cp[P_TF])
    st[s + PREV] = meas
    if integrate:
        lim = cp[c + ILIM]
        st[s + INTEG] = min(max(st[s + INTEG] + e * h, -lim), lim)
    return cp[c + KP] * e + cp[c + KI] * st[s + INTEG] + cp[c + KD] * (de - st[s + RATE])


@njit(cache=True, error_model="numpy")
def pid_step(st, cp, q, x, y, psi, ref, k, out):
    """One control period of the PID baseline; same outputs as ``adrc_step``."""
    psi_c = unwrap(st, S_PSI_LAST, S_PSI_UNWRAP, psi)
    target = yaw_reference(cp[P_YAW_MODE], cp[P_LOS_GAIN], x, y, ref, k)
    ref_c = unwrap(st, S_REF_LAST, S_REF_UNWRAP, target)
    integrate = st[S_SCALE] >= 1.0
    tau_x = _pid(st, S_X, cp, P_X, ref[k, XR] - x, ref[k, VXR], x, integrate)
    tau_y = _pid(st, S_Y, cp, P_Y, ref[k, YR] - y, ref[k, VYR], y, integrate)
    # Yaw derivative on the error: the reference's rate minus the measured rate.
    st[S_REF_RATE] = filtered_rate(st[S_REF_PREV], ref_c, st[S_REF_RATE], cp[P_H], cp[P_TF])
    st[S_REF_PREV] = ref_c
    tau_r = _pid(st, S_YAW, cp, P_YAW, wrap_angle(ref_c - psi_c), st[S_REF_RATE], psi_c,
                 integrate)
    c, s = math.cos(psi), math.sin(psi)
    tau_u = tau_x * c + tau_y * s  # eq. 16
    scale = allocate_kernel(tau_u, tau_r, q, out)
    tu, tr = wrench_kernel(out, q[A_ARM])
    st[S_SCALE] = scale
    out[O_TAU_U_DEM], out[O_TAU_R_DEM], out[O_TAU_U], out[O_TAU_R] = tau_u, tau_r, tu, tr
    out[O_SCALE] = scale
    out[O_PSI_D] = target
