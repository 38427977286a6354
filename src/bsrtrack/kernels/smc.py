"""Baseline: sliding-mode tracking with a boundary layer (X, Y and yaw channels).

Per channel, with error ``e = ref - meas`` and its rate ``de`` (reference
velocity minus a filtered finite-difference rate of the camera pose), the
sliding variable ``s = de + lam e`` and the law, for X (Y likewise),

    tau_x = m11 (x_r'' + lam de + K sat(s / phi)) + d11 x'

and for yaw ``tau_r = m33 (lam de + K sat(s / phi)) + d33 r``, with the
controller's nominal model ``m11, d11, m33, d33`` (Table I unless the
scenario's ``model`` says otherwise).  The boundary layer ``phi`` replaces
the switching term by a linear one near the surface (no chattering).

Parameters ``cp`` follow ``SMC_PARAMS`` (the type, an ``SMC_CHANNEL`` block
per channel at ``SM_X, SM_Y, SM_YAW`` with fields ``SC_*``, then the model
and globals ``SM_M11 .. SM_LOS_GAIN``); the state follows ``SMC_STATE``.
"""


from numba import njit

from .common import wrap_angle
from .guidance import (
    allocate_outputs,
    filtered_rate,
    sat,
    unwrap,
    unwrap_reset,
    yaw_reference,
)
from .layout import Layout
from .reference import AXR, AYR, VXR, VYR, XR, YR

SMC_CHANNEL = Layout("SMC channel", "lam gain phi")
SC_LAM, SC_GAIN, SC_PHI = SMC_CHANNEL.at("lam gain phi")
SMC_PARAMS = Layout("SMC parameters", [
    "type", ("x", SMC_CHANNEL), ("y", SMC_CHANNEL), ("yaw", SMC_CHANNEL),
    "m11", "d11", "m33", "d33", "h", "tf", "yaw_mode", "los_gain",
])
SM_X, SM_Y, SM_YAW = SMC_PARAMS.at("x y yaw")
SM_M11, SM_D11, SM_M33, SM_D33, SM_H, SM_TF, SM_YAW_MODE, SM_LOS_GAIN = SMC_PARAMS.at(
    "m11 d11 m33 d33 h tf yaw_mode los_gain")
N_SMC_PARAMS = SMC_PARAMS.size

# State: per channel (and the yaw reference) the previous sample and the rate estimate.
SMC_RATE_STATE = Layout("SMC rate state", "prev rate")
SR_PREV, SR_RATE = SMC_RATE_STATE.at("prev rate")
SMC_STATE = Layout("SMC state", [
    ("x", SMC_RATE_STATE), ("y", SMC_RATE_STATE), ("yaw", SMC_RATE_STATE),
    ("ref", SMC_RATE_STATE), "psi_last", "psi_unwrap", "ref_last", "ref_unwrap",
])
SS_X, SS_Y, SS_YAW, SS_REF = SMC_STATE.at("x y yaw ref")
SS_PSI_LAST, SS_PSI_UNWRAP, SS_REF_LAST, SS_REF_UNWRAP = SMC_STATE.at(
    "psi_last psi_unwrap ref_last ref_unwrap")
N_SMC_STATE = SMC_STATE.size


@njit(cache=True, error_model="numpy")
def smc_reset(st, cp, x, y, psi, ref, k):
    """Zero rates; start the differences at the first pose and yaw reference."""
    for i in range(N_SMC_STATE):
        st[i] = 0.0
    st[SS_X + SR_PREV], st[SS_Y + SR_PREV], st[SS_YAW + SR_PREV] = x, y, psi
    st[SS_PSI_LAST] = st[SS_PSI_UNWRAP] = psi
    target = yaw_reference(cp[SM_YAW_MODE], cp[SM_LOS_GAIN], x, y, ref, k)
    unwrap_reset(st, SS_REF_LAST, SS_REF_UNWRAP, target, psi)
    st[SS_REF + SR_PREV] = st[SS_REF_UNWRAP]


@njit(cache=True, error_model="numpy")
def _rate(st, s, cp, meas):
    st[s + SR_RATE] = filtered_rate(st[s + SR_PREV], meas, st[s + SR_RATE], cp[SM_H], cp[SM_TF])
    st[s + SR_PREV] = meas
    return st[s + SR_RATE]


@njit(cache=True, error_model="numpy")
def _surface_law(cp, c, e, de, acc):
    lam = cp[c + SC_LAM]
    s = de + lam * e
    return acc + lam * de + cp[c + SC_GAIN] * sat(s / cp[c + SC_PHI])


@njit(cache=True, error_model="numpy")
def smc_step(st, cp, q, x, y, psi, ref, k, out):
    """One control period of the sliding-mode baseline; same outputs as ``adrc_step``."""
    psi_c = unwrap(st, SS_PSI_LAST, SS_PSI_UNWRAP, psi)
    target = yaw_reference(cp[SM_YAW_MODE], cp[SM_LOS_GAIN], x, y, ref, k)
    ref_c = unwrap(st, SS_REF_LAST, SS_REF_UNWRAP, target)
    vx = _rate(st, SS_X, cp, x)
    vy = _rate(st, SS_Y, cp, y)
    rate = _rate(st, SS_YAW, cp, psi_c)
    ref_rate = _rate(st, SS_REF, cp, ref_c)
    m11, d11 = cp[SM_M11], cp[SM_D11]
    tau_x = m11 * _surface_law(cp, SM_X, ref[k, XR] - x, ref[k, VXR] - vx, ref[k, AXR]) + d11 * vx
    tau_y = m11 * _surface_law(cp, SM_Y, ref[k, YR] - y, ref[k, VYR] - vy, ref[k, AYR]) + d11 * vy
    tau_r = (cp[SM_M33] * _surface_law(cp, SM_YAW, wrap_angle(ref_c - psi_c), ref_rate - rate, 0.0)
             + cp[SM_D33] * rate)
    allocate_outputs(tau_x, tau_y, tau_r, psi, target, q, out)
