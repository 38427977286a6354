"""Baseline: PID tracking in the paper's structure (X, Y and yaw channels).

X and Y PIDs give inertial forces ``tau_x, tau_y`` combined into the surge
force by eq. (16); a yaw PID tracks the azimuth or LOS heading.  Derivative
terms act on the error rate: the reference velocity (for yaw, a filtered
difference of the yaw reference) minus a filtered finite-difference rate of
the camera pose.  Anti-windup: the integrators stop while the allocator
is scaling the demand, and are clamped to ``i_limit``.

Parameters ``cp`` follow ``PID_PARAMS`` (the type, a ``PID_CHANNEL`` block
per channel at ``P_X, P_Y, P_YAW`` with fields ``PC_*``, then the globals
``P_H .. P_LOS_GAIN``); the state follows ``PID_STATE`` (``PS_*``).
"""


from numba import njit

from .common import wrap_angle
from .guidance import allocate_outputs, filtered_rate, unwrap, unwrap_reset, yaw_reference
from .layout import Layout
from .outputs import O_SCALE
from .reference import VXR, VYR, XR, YR

PID_CHANNEL = Layout("PID channel", "kp ki kd i_limit")
PC_KP, PC_KI, PC_KD, PC_ILIM = PID_CHANNEL.at("kp ki kd i_limit")
PID_PARAMS = Layout("PID parameters", [
    "type", ("x", PID_CHANNEL), ("y", PID_CHANNEL), ("yaw", PID_CHANNEL),
    "h", "tf", "yaw_mode", "los_gain",
])
P_X, P_Y, P_YAW = PID_PARAMS.at("x y yaw")
P_H, P_TF, P_YAW_MODE, P_LOS_GAIN = PID_PARAMS.at("h tf yaw_mode los_gain")
N_PID_PARAMS = PID_PARAMS.size

# State: per channel [integral, previous measurement, rate estimate].
PID_CHANNEL_STATE = Layout("PID channel state", "integ prev rate")
PI_INTEG, PI_PREV, PI_RATE = PID_CHANNEL_STATE.at("integ prev rate")
PID_STATE = Layout("PID state", [
    ("x", PID_CHANNEL_STATE), ("y", PID_CHANNEL_STATE), ("yaw", PID_CHANNEL_STATE),
    "psi_last", "psi_unwrap", "ref_last", "ref_unwrap", "scale",
    "ref_prev", "ref_rate",  # the yaw reference's rate estimate
])
PS_X, PS_Y, PS_YAW = PID_STATE.at("x y yaw")
PS_PSI_LAST, PS_PSI_UNWRAP, PS_REF_LAST, PS_REF_UNWRAP, PS_SCALE = PID_STATE.at(
    "psi_last psi_unwrap ref_last ref_unwrap scale")
PS_REF_PREV, PS_REF_RATE = PID_STATE.at("ref_prev ref_rate")
N_PID_STATE = PID_STATE.size


@njit(cache=True, error_model="numpy")
def pid_reset(st, cp, x, y, psi, ref, k):
    """Zero integrals and rates; start the differences at the first pose."""
    for i in range(N_PID_STATE):
        st[i] = 0.0
    st[PS_X + PI_PREV], st[PS_Y + PI_PREV], st[PS_YAW + PI_PREV] = x, y, psi
    st[PS_PSI_LAST] = st[PS_PSI_UNWRAP] = psi
    target = yaw_reference(cp[P_YAW_MODE], cp[P_LOS_GAIN], x, y, ref, k)
    unwrap_reset(st, PS_REF_LAST, PS_REF_UNWRAP, target, psi)
    st[PS_REF_PREV] = st[PS_REF_UNWRAP]
    st[PS_SCALE] = 1.0


@njit(cache=True, error_model="numpy")
def _pid(st, s, cp, c, e, de, meas, integrate):
    h = cp[P_H]
    st[s + PI_RATE] = filtered_rate(st[s + PI_PREV], meas, st[s + PI_RATE], h, cp[P_TF])
    st[s + PI_PREV] = meas
    if integrate:
        lim = cp[c + PC_ILIM]
        st[s + PI_INTEG] = min(max(st[s + PI_INTEG] + e * h, -lim), lim)
    return cp[c + PC_KP] * e + cp[c + PC_KI] * st[s + PI_INTEG] + cp[c + PC_KD] * (de - st[s + PI_RATE])


@njit(cache=True, error_model="numpy")
def pid_step(st, cp, q, x, y, psi, ref, k, out):
    """One control period of the PID baseline; same outputs as ``adrc_step``."""
    psi_c = unwrap(st, PS_PSI_LAST, PS_PSI_UNWRAP, psi)
    target = yaw_reference(cp[P_YAW_MODE], cp[P_LOS_GAIN], x, y, ref, k)
    ref_c = unwrap(st, PS_REF_LAST, PS_REF_UNWRAP, target)
    integrate = st[PS_SCALE] >= 1.0
    tau_x = _pid(st, PS_X, cp, P_X, ref[k, XR] - x, ref[k, VXR], x, integrate)
    tau_y = _pid(st, PS_Y, cp, P_Y, ref[k, YR] - y, ref[k, VYR], y, integrate)
    # Yaw derivative on the error: the reference's rate minus the measured rate.
    st[PS_REF_RATE] = filtered_rate(st[PS_REF_PREV], ref_c, st[PS_REF_RATE], cp[P_H], cp[P_TF])
    st[PS_REF_PREV] = ref_c
    tau_r = _pid(st, PS_YAW, cp, P_YAW, wrap_angle(ref_c - psi_c), st[PS_REF_RATE], psi_c,
                 integrate)
    allocate_outputs(tau_x, tau_y, tau_r, psi, target, q, out)
    st[PS_SCALE] = out[O_SCALE]
