"""The paper's tracking framework (Section III): X, Y and yaw ADRCs.

Controller parameters ``cp`` are a flat float64 vector: three channel
blocks (X, Y, yaw; ``CH_*`` offsets, fields ``R0 .. DELTA``) followed by the
global options (``G_*``).  Controller state ``st`` is a flat vector
(``S_*``).  ``bsrtrack.controller`` builds both from dataclasses.
"""

import math

from numba import njit

from .adrc import eso_correct, eso_gains, feedback, td_update
from .common import wrap_angle
from .thrust import A_ARM, allocate_kernel, wrench_kernel

# Channel block fields; L1-L3 are the ESO gains, filled by `fill_eso_gains`.
R0, H0, TD_H, VMAX, KP, KD, WO, B0, LAW, A1, A2, DELTA, L1, L2, L3 = range(15)
N_CHANNEL = 15
CH_X, CH_Y, CH_YAW = 0, N_CHANNEL, 2 * N_CHANNEL
# Global options.
G_H = 3 * N_CHANNEL  # control period [s]
G_ESO_METHOD = G_H + 1  # ESO_EULER or ESO_ZOH
G_ESO_INPUT = G_H + 2  # INPUT_APPLIED or INPUT_COMMANDED
G_YAW_MODE = G_H + 3  # YAW_AZIMUTH or YAW_LOS
G_LOS_GAIN = G_H + 4  # kb [1/s]
G_TD_INIT = G_H + 5  # TD_INIT_MEASURED or TD_INIT_REFERENCE
N_CTRL_PARAMS = G_H + 6

INPUT_APPLIED, INPUT_COMMANDED = 0, 1
YAW_AZIMUTH, YAW_LOS = 0, 1
TD_INIT_MEASURED, TD_INIT_REFERENCE = 0, 1

# State: per channel [v1, v2, z1, z2, z3] (TD outputs, ESO estimates).
V1, V2, Z1, Z2, Z3 = range(5)
SX, SY, SYAW = 0, 5, 10
S_REF_LAST, S_REF_UNWRAP, S_PSI_LAST, S_PSI_UNWRAP = 15, 16, 17, 18
S_UX, S_UY, S_UR = 19, 20, 21
N_CTRL_STATE = 22

# Outputs of one step.  The first four are the propeller forces [N], so the
# allocator can write into ``out`` directly.
O_F1 = 0
O_TAU_U_DEM, O_TAU_R_DEM, O_TAU_U, O_TAU_R, O_SCALE, O_PSI_D = 4, 5, 6, 7, 8, 9
N_CTRL_OUT = 10


@njit(cache=True)
def fill_eso_gains(cp):
    """Compute each channel's ESO gains from its ``WO``, the period and the method."""
    for c in (CH_X, CH_Y, CH_YAW):
        cp[c + L1], cp[c + L2], cp[c + L3] = eso_gains(cp[c + WO], cp[G_H], cp[G_ESO_METHOD])


@njit(cache=True)
def yaw_reference(cp, x, y, xr, yr, vxr, vyr):
    """Heading the yaw ADRC tracks [rad], wrapped.

    ``YAW_AZIMUTH``: the paper's azimuth ``beta = atan2(e_y, e_x)``.
    ``YAW_LOS``: the line-of-sight blend ``atan2(yr' + kb e_y, xr' + kb e_x)``,
    the azimuth when far from the reference and the path heading when close.
    """
    ex = xr - x
    ey = yr - y
    if cp[G_YAW_MODE] == YAW_LOS:
        kb = cp[G_LOS_GAIN]
        return math.atan2(vyr + kb * ey, vxr + kb * ex)
    return math.atan2(ey, ex)


@njit(cache=True)
def _unwrap(st, last, acc, angle):
    st[acc] += wrap_angle(angle - st[last])
    st[last] = angle
    return st[acc]


@njit(cache=True)
def adrc_reset(st, cp, x, y, psi, xr, yr, vxr, vyr):
    """Initialise the controller state from the first pose and reference.

    ESOs start at the measurement with zero rate and disturbance.  TDs
    start at the measurement (``TD_INIT_MEASURED``) or at the reference
    (``TD_INIT_REFERENCE``), with zero rate.  The yaw reference is unwrapped
    onto the branch nearest the measured heading.
    """
    for i in range(N_CTRL_STATE):
        st[i] = 0.0
    ref = yaw_reference(cp, x, y, xr, yr, vxr, vyr)
    st[S_PSI_LAST] = psi
    st[S_PSI_UNWRAP] = psi
    st[S_REF_LAST] = ref
    st[S_REF_UNWRAP] = psi + wrap_angle(ref - psi)
    measured = (x, y, psi)
    if cp[G_TD_INIT] == TD_INIT_REFERENCE:
        target = (xr, yr, st[S_REF_UNWRAP])
    else:
        target = measured
    for c in range(3):
        s = 5 * c
        st[s + V1] = target[c]
        st[s + Z1] = measured[c]


@njit(cache=True)
def _channel(st, s, cp, c, y, v, u_prev, wrap_error):
    """TD + ESO + feedback of one channel; returns its control (eq. 11)."""
    h = cp[G_H]
    b0 = cp[c + B0]
    z1, z2, z3 = eso_correct(
        st[s + Z1], st[s + Z2], st[s + Z3], y, u_prev, b0, h, cp[G_ESO_METHOD],
        cp[c + L1], cp[c + L2], cp[c + L3],
    )
    v1, v2 = td_update(
        st[s + V1], st[s + V2], v, cp[c + R0], cp[c + H0], cp[c + TD_H], cp[c + VMAX]
    )
    st[s + Z1], st[s + Z2], st[s + Z3] = z1, z2, z3
    st[s + V1], st[s + V2] = v1, v2
    e1 = v1 - z1
    if wrap_error:
        e1 = wrap_angle(e1)
    u0 = feedback(e1, v2 - z2, cp[c + KP], cp[c + KD], cp[c + LAW], cp[c + A1],
                  cp[c + A2], cp[c + DELTA])
    return (u0 - z3) / b0


@njit(cache=True)
def adrc_step(st, cp, q, x, y, psi, xr, yr, vxr, vyr, out):
    """One 50 Hz step of the tracking framework (Fig. 3).

    Parameters
    ----------
    st : ndarray, shape (N_CTRL_STATE,)
        Controller state, updated in place.
    cp : ndarray, shape (N_CTRL_PARAMS,)
        Controller parameters.
    q : ndarray, shape (4,)
        Allocator parameters ``[a, f_static, f_min, f_max]``.
    x, y, psi : float
        Measured pose [m, m, rad] (any branch of psi).
    xr, yr, vxr, vyr : float
        Reference position [m] and velocity [m/s] (the velocity is used
        only by the line-of-sight yaw reference).
    out : ndarray, shape (N_CTRL_OUT,)
        Receives the propeller forces, the demanded and applied wrench, the
        allocator's scale and the yaw reference.
    """
    psi_c = _unwrap(st, S_PSI_LAST, S_PSI_UNWRAP, psi)
    ref = yaw_reference(cp, x, y, xr, yr, vxr, vyr)
    ref_c = _unwrap(st, S_REF_LAST, S_REF_UNWRAP, ref)
    tau_x = _channel(st, SX, cp, CH_X, x, xr, st[S_UX], False)  # eq. 9-13
    tau_y = _channel(st, SY, cp, CH_Y, y, yr, st[S_UY], False)  # eq. 14-15
    tau_r = _channel(st, SYAW, cp, CH_YAW, psi_c, ref_c, st[S_UR], True)  # eq. 17-18
    c, s = math.cos(psi), math.sin(psi)
    tau_u = tau_x * c + tau_y * s  # eq. 16
    scale = allocate_kernel(tau_u, tau_r, q, out)  # writes out[0:4]
    tu_app, tr_app = wrench_kernel(out, q[A_ARM])
    if cp[G_ESO_INPUT] == INPUT_COMMANDED:
        st[S_UX], st[S_UY], st[S_UR] = tau_x, tau_y, tau_r
    else:
        # What the allocator actually delivers, projected on X and Y (eq. 10, 15).
        st[S_UX], st[S_UY], st[S_UR] = c * tu_app, s * tu_app, tr_app
    out[O_TAU_U_DEM] = tau_u
    out[O_TAU_R_DEM] = tau_r
    out[O_TAU_U] = tu_app
    out[O_TAU_R] = tr_app
    out[O_SCALE] = scale
    out[O_PSI_D] = ref
