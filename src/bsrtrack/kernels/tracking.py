"""The paper's tracking framework (Section III): X, Y and yaw ADRCs.

Controller parameters ``cp`` are a flat float64 vector: ``cp[0]`` is the
controller type (``bsrtrack.kernels.controllers``), then three channel
blocks (X, Y, yaw; ``CH_*`` offsets, fields ``R0 .. L3``) and the global
options (``G_*``).  Controller state ``st`` is a flat vector (``S_*``).
``bsrtrack.controller`` builds both from dataclasses.
"""

import math

from numba import njit

from .adrc import eso_correct, eso_gains, feedback, td_update
from .common import wrap_angle
from .guidance import filtered_rate, unwrap, unwrap_reset, yaw_reference
from .reference import AXR, AYR, PSIR, RR, VXR, VYR, XR, YR
from .thrust import A_ARM, F_MAX, F_MIN, F_STATIC, allocate_kernel, wrench_kernel

# Channel block fields; L1-L3 are the ESO gains, filled by `fill_eso_gains`.
R0, H0, TD_H, VMAX, KP, KD, WO, B0, LAW, A1, A2, DELTA, L1, L2, L3 = range(15)
N_CHANNEL = 15
CH_X, CH_Y, CH_YAW = 1, 1 + N_CHANNEL, 1 + 2 * N_CHANNEL
# Global options.
G_H = 1 + 3 * N_CHANNEL  # control period [s]
G_ESO_METHOD = G_H + 1  # ESO_EULER or ESO_ZOH
G_ESO_INPUT = G_H + 2  # INPUT_APPLIED or INPUT_COMMANDED
G_YAW_MODE = G_H + 3  # guidance.YAW_AZIMUTH or YAW_LOS
G_LOS_GAIN = G_H + 4  # kb [1/s]
G_TD_INIT = G_H + 5  # TD_INIT_MEASURED or TD_INIT_REFERENCE
G_FEEDFORWARD = G_H + 6  # 1: track the reference with its velocity and acceleration
G_SIDESLIP = G_H + 7  # 1: steer the course, not the heading (ESO sideslip estimate)
G_YAW_FF = G_H + 8  # 1: yaw tracks its reference directly, with the path heading rate
G_YAW_PRIORITY = G_H + 9  # 1: the allocator's margin goes to the yaw moment first
G_SURGE_GATE = G_H + 10  # n >= 0: forward surge times max(cos(heading error), 0)^n (0: off)
G_SPEED_MARGIN = G_H + 11  # [m/s] no forward surge above the reference speed plus this (0: off)
G_TARGET_RATE = G_H + 12  # [s] > 0: yaw rate reference adds the target's own rate, so filtered
N_ADRC_PARAMS = G_H + 13

INPUT_APPLIED, INPUT_COMMANDED = 0, 1
MAX_SLIP = 0.3  # [rad] largest sideslip the compensation believes
TD_INIT_MEASURED, TD_INIT_REFERENCE = 0, 1

# State: per channel [v1, v2, z1, z2, z3] (TD outputs, ESO estimates).
V1, V2, Z1, Z2, Z3 = range(5)
SX, SY, SYAW = 0, 5, 10
S_REF_LAST, S_REF_UNWRAP, S_PSI_LAST, S_PSI_UNWRAP = 15, 16, 17, 18
S_UX, S_UY, S_UR = 19, 20, 21
S_DEV_LAST, S_DEV_RATE = 22, 23  # yaw target minus path heading [rad], its filtered rate
N_ADRC_STATE = 24

# Outputs of one step (shared by every controller type).  The first four
# are the propeller forces [N], so the allocator writes into ``out`` directly.
O_F1 = 0
O_TAU_U_DEM, O_TAU_R_DEM, O_TAU_U, O_TAU_R, O_SCALE, O_PSI_D = 4, 5, 6, 7, 8, 9
O_DIAG = 10  # 16 controller internals for the trace (ADRC: TD and ESO states)
N_DIAG = 16
N_CTRL_OUT = O_DIAG + N_DIAG


@njit(cache=True, error_model="numpy")
def fill_eso_gains(cp):
    """Compute each channel's ESO gains from its ``WO``, the period and the method."""
    for c in (CH_X, CH_Y, CH_YAW):
        cp[c + L1], cp[c + L2], cp[c + L3] = eso_gains(cp[c + WO], cp[G_H], cp[G_ESO_METHOD])


@njit(cache=True, error_model="numpy")
def _yaw_target(st, cp, x, y, ref, k):
    """Yaw reference [rad, wrapped]: azimuth or LOS, as a course or a heading."""
    target = yaw_reference(cp[G_YAW_MODE], cp[G_LOS_GAIN], x, y, ref, k)
    if cp[G_SIDESLIP] == 1.0:
        # Steer the course: heading = desired course - sideslip, with the
        # sideslip from the ESO velocity estimates (course minus heading).
        vx, vy = st[SX + Z2], st[SY + Z2]
        if vx * vx + vy * vy > 1e-6:
            # Only a physical sideslip: moving backwards is not a slip of pi.
            slip = wrap_angle(math.atan2(vy, vx) - st[S_PSI_UNWRAP])
            target = wrap_angle(target - min(max(slip, -MAX_SLIP), MAX_SLIP))
    return target


@njit(cache=True, error_model="numpy")
def adrc_reset(st, cp, x, y, psi, ref, k):
    """Initialise the controller state from the first pose and reference row ``ref[k]``.

    ESOs start at the measurement with zero rate and disturbance.  TDs
    start at the measurement (``TD_INIT_MEASURED``) or at the reference
    (``TD_INIT_REFERENCE``), with zero rate.  The yaw reference is unwrapped
    onto the branch nearest the measured heading.
    """
    for i in range(N_ADRC_STATE):
        st[i] = 0.0
    st[S_PSI_LAST] = psi
    st[S_PSI_UNWRAP] = psi
    target = _yaw_target(st, cp, x, y, ref, k)
    unwrap_reset(st, S_REF_LAST, S_REF_UNWRAP, target, psi)
    st[S_DEV_LAST] = wrap_angle(target - ref[k, PSIR])
    measured = (x, y, psi)
    if cp[G_TD_INIT] == TD_INIT_REFERENCE:
        start = (ref[k, XR], ref[k, YR], st[S_REF_UNWRAP])
    else:
        start = measured
    for c in range(3):
        s = 5 * c
        st[s + V1] = start[c]
        st[s + Z1] = measured[c]


@njit(cache=True, error_model="numpy")
def _observe(st, s, cp, c, y, u_prev):
    """ESO update of one channel from measurement ``y`` and last input."""
    z1, z2, z3 = eso_correct(
        st[s + Z1], st[s + Z2], st[s + Z3], y, u_prev, cp[c + B0], cp[G_H], cp[G_ESO_METHOD],
        cp[c + L1], cp[c + L2], cp[c + L3],
    )
    st[s + Z1], st[s + Z2], st[s + Z3] = z1, z2, z3


@njit(cache=True, error_model="numpy")
def _control(st, s, cp, c, v, dv, a_ff, wrap_error):
    """TD toward ``v`` and the feedback law of one channel; its control (eq. 11).

    ``dv`` is added to the TD's rate and ``a_ff`` to the virtual control
    (both zero in the paper's framework).
    """
    v1, v2 = td_update(st[s + V1], st[s + V2], v, cp[c + R0], cp[c + H0], cp[c + TD_H],
                       cp[c + VMAX])
    st[s + V1], st[s + V2] = v1, v2
    e1 = v1 - st[s + Z1]
    if wrap_error:
        e1 = wrap_angle(e1)
    u0 = feedback(e1, v2 + dv - st[s + Z2], cp[c + KP], cp[c + KD], cp[c + LAW], cp[c + A1],
                  cp[c + A2], cp[c + DELTA]) + a_ff
    return (u0 - st[s + Z3]) / cp[c + B0]


@njit(cache=True, error_model="numpy")
def _feedforward_control(st, s, cp, c, pos, vel, acc, wrap_error):
    """Feed-forward tracking: PD on the reference itself plus its acceleration.

    No TD, so no lag; the feedback law (``LAW``) and the ESO are the channel's.
    """
    e1 = pos - st[s + Z1]
    if wrap_error:
        e1 = wrap_angle(e1)
    u0 = feedback(e1, vel - st[s + Z2], cp[c + KP], cp[c + KD], cp[c + LAW], cp[c + A1],
                  cp[c + A2], cp[c + DELTA]) + acc
    return (u0 - st[s + Z3]) / cp[c + B0]


@njit(cache=True, error_model="numpy")
def _shape_demand(st, cp, q, tau_u, tau_r, target, psi_c, c, s, v_ref):
    """ADRC+ demand shaping before the allocator; returns ``(tau_u, tau_r)``.

    Surge gate: forward surge is multiplied by ``max(cos(e_psi), 0)^n`` with
    ``e_psi`` the heading error, so the robot does not speed away while it
    cannot yet point where it must go.  Speed limit: no forward surge while
    the ESOs' speed estimate along the heading exceeds the reference speed
    ``v_ref`` [m/s] by more than ``G_SPEED_MARGIN``.
    Yaw priority: the yaw moment takes the allocator's margin first (eq. 8's
    proportional scaling shrinks it together with surge) and surge gets what
    is left.
    """
    if tau_u > 0.0 and cp[G_SURGE_GATE] > 0.0:
        g = max(math.cos(wrap_angle(target - psi_c)), 0.0)
        tau_u *= g ** cp[G_SURGE_GATE]
    if tau_u > 0.0 and cp[G_SPEED_MARGIN] > 0.0:
        u_est = st[SX + Z2] * c + st[SY + Z2] * s
        if u_est > v_ref + cp[G_SPEED_MARGIN]:
            tau_u = 0.0
    if cp[G_YAW_PRIORITY] == 1.0:
        margin = 4.0 * min(q[F_MAX] - q[F_STATIC], q[F_STATIC] - q[F_MIN])  # eq. 8: |tu| + |tr|/a
        r_lim = margin * q[A_ARM]
        tau_r = min(max(tau_r, -r_lim), r_lim)
        u_lim = margin - abs(tau_r) / q[A_ARM]
        tau_u = min(max(tau_u, -u_lim), u_lim)
    return tau_u, tau_r


@njit(cache=True, error_model="numpy")
def adrc_step(st, cp, q, x, y, psi, ref, k, out):
    """One 50 Hz step of the tracking framework (Fig. 3).

    Parameters
    ----------
    st : ndarray, shape (>= N_ADRC_STATE,)
        Controller state, updated in place.
    cp : ndarray
        Controller parameters (``cp[0]`` the type).
    q : ndarray, shape (4,)
        Allocator parameters ``[a, f_static, f_min, f_max]``.
    x, y, psi : float
        Measured pose [m, m, rad] (any branch of psi).
    ref : ndarray, shape (n, N_REF)
        Reference table (``bsrtrack.kernels.reference``); row ``k`` is used.
    k : int
        Row of ``ref`` for this step.
    out : ndarray, shape (N_CTRL_OUT,)
        Receives the propeller forces, the demanded and applied wrench, the
        allocator's scale, the yaw reference and the TD/ESO states.
    """
    psi_c = unwrap(st, S_PSI_LAST, S_PSI_UNWRAP, psi)
    _observe(st, SX, cp, CH_X, x, st[S_UX])  # eq. 9-10
    _observe(st, SY, cp, CH_Y, y, st[S_UY])  # eq. 14-15
    _observe(st, SYAW, cp, CH_YAW, psi_c, st[S_UR])  # eq. 17-18
    target = _yaw_target(st, cp, x, y, ref, k)
    ref_c = unwrap(st, S_REF_LAST, S_REF_UNWRAP, target)
    if cp[G_FEEDFORWARD] == 1.0:
        tau_x = _feedforward_control(st, SX, cp, CH_X, ref[k, XR], ref[k, VXR], ref[k, AXR], False)
        tau_y = _feedforward_control(st, SY, cp, CH_Y, ref[k, YR], ref[k, VYR], ref[k, AYR], False)
    else:
        tau_x = _control(st, SX, cp, CH_X, ref[k, XR], 0.0, 0.0, False)  # eq. 11-13
        tau_y = _control(st, SY, cp, CH_Y, ref[k, YR], 0.0, 0.0, False)
    if cp[G_YAW_FF] == 1.0:
        rate = ref[k, RR]
        if cp[G_TARGET_RATE] > 0.0:
            # The target also turns relative to the path (LOS correction,
            # sideslip): without its rate the PD lags it by kd/kp times it.
            dev = wrap_angle(target - ref[k, PSIR])
            step = wrap_angle(dev - st[S_DEV_LAST])
            st[S_DEV_LAST] = dev
            st[S_DEV_RATE] = filtered_rate(0.0, step, st[S_DEV_RATE], cp[G_H], cp[G_TARGET_RATE])
            rate += st[S_DEV_RATE]
        tau_r = _feedforward_control(st, SYAW, cp, CH_YAW, ref_c, rate, 0.0, True)
    else:
        tau_r = _control(st, SYAW, cp, CH_YAW, ref_c, 0.0, 0.0, True)  # eq. 17-18
    c, s = math.cos(psi), math.sin(psi)
    tau_u = tau_x * c + tau_y * s  # eq. 16
    tau_u_dem, tau_r_dem = tau_u, tau_r
    v_ref = math.sqrt(ref[k, VXR] ** 2 + ref[k, VYR] ** 2)
    tau_u, tau_r = _shape_demand(st, cp, q, tau_u, tau_r, target, psi_c, c, s, v_ref)
    scale = allocate_kernel(tau_u, tau_r, q, out)  # writes out[0:4]
    if tau_u != tau_u_dem or tau_r != tau_r_dem:
        # Report the shaping as saturation: the delivered share of the demand.
        need = abs(tau_u_dem) + abs(tau_r_dem) / q[A_ARM]
        scale = min(scale, (abs(tau_u) + abs(tau_r) / q[A_ARM]) / need) if need > 0.0 else scale
    tu_app, tr_app = wrench_kernel(out, q[A_ARM])
    if cp[G_ESO_INPUT] == INPUT_COMMANDED:
        st[S_UX], st[S_UY], st[S_UR] = tau_x, tau_y, tau_r
    else:
        # What the allocator actually delivers, projected on X and Y (eq. 10, 15).
        st[S_UX], st[S_UY], st[S_UR] = c * tu_app, s * tu_app, tr_app
    out[O_TAU_U_DEM] = tau_u_dem
    out[O_TAU_R_DEM] = tau_r_dem
    out[O_TAU_U] = tu_app
    out[O_TAU_R] = tr_app
    out[O_SCALE] = scale
    out[O_PSI_D] = target


@njit(cache=True, error_model="numpy")
def adrc_diag(st, out):
    """TD outputs, ESO estimates and unwrapped psi into ``out[O_DIAG:]`` (for traces)."""
    j = O_DIAG
    for ch in (SX, SY, SYAW):
        out[j], out[j + 1] = st[ch + V1], st[ch + V2]
        j += 2
    for ch in (SX, SY, SYAW):
        out[j], out[j + 1], out[j + 2] = st[ch + Z1], st[ch + Z2], st[ch + Z3]
        j += 3
    out[j] = st[S_PSI_UNWRAP]
