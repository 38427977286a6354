"""The paper's tracking framework (Section III): X, Y and yaw ADRCs.

Controller parameters ``cp`` follow the field table ``ADRC_PARAMS``: the
controller type (``bsrtrack.kernels.controllers``), three channel blocks
(``x``, ``y``, ``yaw``, each an ``ADRC_CHANNEL``: offsets ``CH_*``, fields
``AC_*``) and the global options (``G_*``).  Controller state ``st``
follows ``ADRC_STATE`` (``S*``).  ``bsrtrack.controller`` packs both by
field name from dataclasses.
"""

import math

from numba import njit

from .adrc import ESO_TEXTBOOK, LAW_PD, eso_correct, eso_gains, feedback, td_update
from .common import wrap_angle
from .guidance import (
    YAW_LOS,
    allocate_outputs,
    current_observe,
    filtered_rate,
    unwrap,
    unwrap_reset,
    water_course_rate,
    yaw_reference,
)
from .layout import Layout
from .outputs import DIAGNOSTICS, O_DIAG, O_SCALE, O_TAU_R_DEM, O_TAU_U_DEM
from .reference import AXR, AYR, N_REF, PSIR, RR, VXR, VYR, XR, YR
from .thrust import A_ARM, F_MAX, F_MIN, F_STATIC

# One channel's block (Table II); L1-L3 are the ESO gains, filled by `fill_eso_gains`.
ADRC_CHANNEL = Layout("ADRC channel",
                      "r0 h0 td_h v_max kp kd wo b0 law a1 a2 delta l1 l2 l3")
(AC_R0, AC_H0, AC_TD_H, AC_VMAX, AC_KP, AC_KD, AC_WO, AC_B0, AC_LAW, AC_A1, AC_A2, AC_DELTA,
 AC_L1, AC_L2, AC_L3) = ADRC_CHANNEL.at("r0 h0 td_h v_max kp kd wo b0 law a1 a2 delta l1 l2 l3")
N_CHANNEL = ADRC_CHANNEL.size
ADRC_PARAMS = Layout("ADRC parameters", [
    "type", ("x", ADRC_CHANNEL), ("y", ADRC_CHANNEL), ("yaw", ADRC_CHANNEL),
    "h",            # control period [s]
    "eso_method",   # ESO_EULER, ESO_ZOH or ESO_TEXTBOOK
    "eso_input",    # INPUT_APPLIED or INPUT_COMMANDED
    "yaw_mode",     # guidance.YAW_AZIMUTH or YAW_LOS
    "los_gain",     # kb [1/s]
    "td_init",      # TD_INIT_MEASURED or TD_INIT_REFERENCE
    "feedforward",  # 1: track the reference with its velocity and acceleration
    "sideslip",     # 1: steer the course, not the heading (ESO sideslip estimate)
    "yaw_ff",       # 1: yaw tracks its reference directly, with the path heading rate
    "yaw_priority",  # 1: the allocator's margin goes to the yaw moment first
    "surge_gate",   # n >= 0: forward surge times max(cos(heading error), 0)^n (0: off)
    "speed_margin",  # [m/s] no forward surge above the reference speed plus this (0: off)
    "target_rate",  # [s] > 0: yaw rate reference adds the target's own rate, so filtered
    "yaw_brake",    # (0, 1]: far from its target yaw closes on a braking curve with this
                    # share of the yaw acceleration authority b0 tau_r,max (0: linear PD)
    "yaw_accel_ff",  # 1: the yaw law adds the path heading's acceleration (difference of rr)
    "current_gain",  # [1/s] > 0: estimate the current, steer the LOS through the water
    "current_max",  # [m/s] bound on the current estimate
    "sway_time",    # [s] m11/d22 of the quasi-steady sway the current observer expects
    "current_filter",  # [s] time constant of the low-pass on the observer's innovation
    "slip_rate_ff",  # 1: the yaw rate reference adds the quasi-steady sideslip's rate
                     # sway_time * rr' (the sideslip compensation turns the target by it)
    "slip_filter",  # [s] > 0: sideslip = quasi-steady -sway_time rr plus the measured
                    # slip's deviation from it, low-passed with this time constant
    "hold_radius",  # [m] > 0: within this of a reference at rest, hold the path heading
    "progress_distance",  # [m] > 0: path parameter governed by the controller (0: the clock)
    "progress_heading",  # [rad] heading error at which the path parameter stops
    "progress_catchup",  # [s] time constant in which the path parameter makes up its lag
    "progress_max",  # largest rate of the path parameter against the clock (>= 1)
    "speed_gate",  # n > 0: the speed margin's cap times max(cos(heading error), 0)^n (0: off)
    "yaw_preview",  # [s] > 0: the yaw channel steers by the reference row this far ahead
    "approach_distance",  # [m] > 0: farther than this from the reference, approach gains
    "approach_brake",  # yaw_brake while approaching
    "approach_margin",  # [m/s] speed_margin while approaching
    "approach_once",  # 1: the approach phase ends for good once the robot is within D / 2
    "hold_estimate",  # 1: at a reference at rest, steer by the ESOs' position estimates
    "reverse",  # 1: travel tail-first when the start's course is behind the heading
    "approach_heading",  # [rad] > 0: a heading error from half of this also approaches
    "plus",  # 1: some ADRC+ mechanism is on (`adrc_track`); 0: the paper's framework (`adrc_paper`)
])
CH_X, CH_Y, CH_YAW = ADRC_PARAMS.at("x y yaw")
(G_H, G_ESO_METHOD, G_ESO_INPUT, G_YAW_MODE, G_LOS_GAIN, G_TD_INIT, G_FEEDFORWARD, G_SIDESLIP,
 G_YAW_FF) = ADRC_PARAMS.at("h eso_method eso_input yaw_mode los_gain td_init feedforward "
                            "sideslip yaw_ff")
G_YAW_PRIORITY, G_SURGE_GATE, G_SPEED_MARGIN, G_TARGET_RATE = ADRC_PARAMS.at(
    "yaw_priority surge_gate speed_margin target_rate")
G_YAW_BRAKE, G_YAW_ACCEL_FF = ADRC_PARAMS.at("yaw_brake yaw_accel_ff")
G_CURRENT_GAIN, G_CURRENT_MAX, G_SWAY_TIME = ADRC_PARAMS.at("current_gain current_max sway_time")
G_CURRENT_FILTER, G_SLIP_RATE_FF, G_SLIP_FILTER, G_HOLD_RADIUS = ADRC_PARAMS.at(
    "current_filter slip_rate_ff slip_filter hold_radius")
G_PROGRESS_DISTANCE, G_PROGRESS_HEADING, G_PROGRESS_CATCHUP, G_PROGRESS_MAX = ADRC_PARAMS.at(
    "progress_distance progress_heading progress_catchup progress_max")
G_SPEED_GATE, G_YAW_PREVIEW = ADRC_PARAMS.at("speed_gate yaw_preview")
G_PLUS = ADRC_PARAMS["plus"]
# What `adrc_configure` reads: every field from ``yaw_ff`` on is an ADRC+
# mechanism's switch (0: off), except these settings of a mechanism, which
# act only while their switch is on.  A field added later counts as a
# switch: at worst it sends the paper's configurations through `adrc_track`.
_PLUS_SETTINGS = ("current_max", "sway_time", "current_filter", "progress_heading",
                  "progress_catchup", "progress_max", "approach_brake", "approach_margin")
_PLUS_SWITCHES = tuple(
    ADRC_PARAMS[n] for n in ADRC_PARAMS.names[ADRC_PARAMS.names.index("yaw_ff"):]
    if n not in _PLUS_SETTINGS and n != "plus")
G_APPROACH_DISTANCE, G_APPROACH_BRAKE, G_APPROACH_MARGIN = ADRC_PARAMS.at(
    "approach_distance approach_brake approach_margin")
G_APPROACH_ONCE, G_HOLD_ESTIMATE, G_REVERSE, G_APPROACH_HEADING = ADRC_PARAMS.at(
    "approach_once hold_estimate reverse approach_heading")
N_ADRC_PARAMS = ADRC_PARAMS.size

INPUT_APPLIED, INPUT_COMMANDED = 0, 1
MAX_SLIP = 0.3  # [rad] largest sideslip the compensation believes
BRAKE_MIN_SPEED = 0.01  # [m/s] reference speed below which the yaw braking curve is off
TD_INIT_MEASURED, TD_INIT_REFERENCE = 0, 1
HALF_PI = 0.5 * math.pi

# State: per channel the TD outputs and ESO estimates, then the unwrapping
# of the yaw reference and of the heading, and the last inputs to the ESOs.
ADRC_CHANNEL_STATE = Layout("ADRC channel state", "v1 v2 z1 z2 z3")
V1, V2, Z1, Z2, Z3 = ADRC_CHANNEL_STATE.at("v1 v2 z1 z2 z3")
ADRC_STATE = Layout("ADRC state", [
    ("x", ADRC_CHANNEL_STATE), ("y", ADRC_CHANNEL_STATE), ("yaw", ADRC_CHANNEL_STATE),
    "ref_last", "ref_unwrap", "psi_last", "psi_unwrap", "ux", "uy", "ur",
    "dev_last", "dev_rate",  # yaw target minus path heading [rad], its filtered rate
    "rr_last", "rr_acc",  # path heading rate at the last step [rad/s], its difference [rad/s^2]
    "cur_x", "cur_y",  # current estimate [m/s], world frame
    "cur_dx", "cur_dy",  # its rate over the last step [m/s^2]
    "cur_e",  # the observer's filtered innovation [m/s]
    "slip_corr",  # low-passed measured sideslip minus the quasi-steady one [rad]
    "prog_lag",  # the clock minus the path parameter [s] (>= 0)
    "prog_rate",  # the path parameter's rate against the clock
    ("prog_row", N_REF),  # the reference row at the path parameter (`progress_row`)
    "approach",  # how far into the approach phase: 0 on track .. 1 far (`_approach`)
    "tail",  # heading offset of the travel direction [rad]: 0 nose-first, pi tail-first
])
SX, SY, SYAW = ADRC_STATE.at("x y yaw")
S_REF_LAST, S_REF_UNWRAP, S_PSI_LAST, S_PSI_UNWRAP = ADRC_STATE.at(
    "ref_last ref_unwrap psi_last psi_unwrap")
S_UX, S_UY, S_UR = ADRC_STATE.at("ux uy ur")
S_DEV_LAST, S_DEV_RATE = ADRC_STATE.at("dev_last dev_rate")
S_RR_LAST, S_RR_ACC = ADRC_STATE.at("rr_last rr_acc")
S_CUR_X, S_CUR_Y, S_CUR_DX, S_CUR_DY, S_CUR_E, S_SLIP_CORR = ADRC_STATE.at(
    "cur_x cur_y cur_dx cur_dy cur_e slip_corr")
S_PROG_LAG, S_PROG_RATE, S_PROG_ROW, S_APPROACH, S_TAIL = ADRC_STATE.at(
    "prog_lag prog_rate prog_row approach tail")
N_ADRC_STATE = ADRC_STATE.size
#: [s] time constant of the low-pass on the path parameter's rate (keeps its rate of
#: change, which the acceleration feed-forward carries, bounded)
PROGRESS_FILTER = 1.0
#: slowest rate of the path parameter against the clock: the waiting reference creeps
#: on, so that its velocity still gives the LOS course the path's direction and the
#: yaw law its braking curve
PROGRESS_MIN = 0.2

# Where `adrc_diag` puts each channel's TD and ESO states among the internals.
_D_TD = tuple(DIAGNOSTICS.block(f"td_{c}1 td_{c}2") for c in ("x", "y", "psi"))
_D_ESO = tuple(DIAGNOSTICS.block(f"eso_{c}1 eso_{c}2 eso_{c}3") for c in ("x", "y", "psi"))
_D_PSI = DIAGNOSTICS["psi_unwrapped"]


@njit(cache=True, error_model="numpy")
def fill_eso_gains(cp):
    """Compute each channel's ESO gains from its ``wo``, the period and the method."""
    for c in (CH_X, CH_Y, CH_YAW):
        cp[c + AC_L1], cp[c + AC_L2], cp[c + AC_L3] = eso_gains(cp[c + AC_WO], cp[G_H],
                                                                cp[G_ESO_METHOD])


@njit(cache=True, error_model="numpy")
def adrc_configure(cp):
    """Finish a packed parameter vector: the ESO gains (`fill_eso_gains`) and
    ``G_PLUS``, whether any ADRC+ switch is on (else `adrc_step` runs `adrc_paper`)."""
    fill_eso_gains(cp)
    plus = 0.0
    for i in _PLUS_SWITCHES:
        if cp[i] != 0.0:
            plus = 1.0
    cp[G_PLUS] = plus


@njit(cache=True, error_model="numpy")
def _current_on(cp):
    """Whether the current observer steers the target (it needs the LOS course)."""
    return cp[G_CURRENT_GAIN] > 0.0 and cp[G_YAW_MODE] == YAW_LOS


@njit(cache=True, error_model="numpy")
def _course(st, cp, x, y, ref, k):
    """Course to steer [rad, wrapped]: azimuth or LOS, through the water with the current."""
    if _current_on(cp):
        return yaw_reference(cp[G_YAW_MODE], cp[G_LOS_GAIN], x, y, ref, k, st[S_CUR_X],
                             st[S_CUR_Y])
    return yaw_reference(cp[G_YAW_MODE], cp[G_LOS_GAIN], x, y, ref, k)


@njit(cache=True, error_model="numpy")
def _yaw_target(st, cp, x, y, ref, k):
    """Yaw reference [rad, wrapped]: the course (`_course`), as a course or a heading.

    Station keeping (``G_HOLD_RADIUS``): while the reference is at rest and the
    course's direction is ill-defined, the target is the path's last heading,
    not the direction to the point, which swings all the way round as the
    robot wanders millimetres about it.  Ill-defined: the LOS vector through
    the water, ``v_r + kb e - v_c``, is shorter than ``kb R`` (with no current,
    the robot is within ``R`` of the point; in a current it is held by the
    current and keeps facing upstream); with the azimuth, ``|e| < R``.

    Travelling tail-first (``st[S_TAIL] = pi``, `adrc_reset`) the heading
    target is the course plus pi and the sideslip is measured from the
    reversed heading (the model is symmetric under that flip: ``u, v`` and
    ``tau_u`` change sign, the yaw row does not).
    """
    tail = st[S_TAIL]
    at_rest = ref[k, VXR] ** 2 + ref[k, VYR] ** 2 < BRAKE_MIN_SPEED ** 2
    if at_rest and cp[G_HOLD_ESTIMATE] == 1.0:
        # At a point the course is the direction to it, atan2(kb e): a camera's noise
        # of a few millimetres swings it round; the ESOs' estimates are filtered.
        x, y = st[SX + Z1], st[SY + Z1]
    if cp[G_HOLD_RADIUS] > 0.0 and at_rest:
        kb = cp[G_LOS_GAIN] if cp[G_YAW_MODE] == YAW_LOS else 1.0
        wx, wy = kb * (ref[k, XR] - x), kb * (ref[k, YR] - y)
        if _current_on(cp):
            wx, wy = wx - st[S_CUR_X], wy - st[S_CUR_Y]
        if wx * wx + wy * wy < (kb * cp[G_HOLD_RADIUS]) ** 2:
            return wrap_angle(ref[k, PSIR] + tail) if tail != 0.0 else ref[k, PSIR]
    target = _course(st, cp, x, y, ref, k)
    if tail != 0.0:
        target = wrap_angle(target + tail)
    if cp[G_SIDESLIP] == 1.0:
        target = _steer_course(st, cp, ref, k, target, tail)
    return target


@njit(cache=True, error_model="numpy")
def _steer_course(st, cp, ref, k, target, tail):
    """``G_SIDESLIP``: the heading that makes the course ``target`` [rad] (``tail``:
    the heading offset of tail-first travel, ``G_REVERSE``, 0 or pi)."""
    # Steer the course: heading = desired course - sideslip, with the
    # sideslip from the ESO velocity estimates (course minus heading),
    # taken through the water when the current is estimated.
    vx, vy = st[SX + Z2], st[SY + Z2]
    if _current_on(cp):
        vx, vy = vx - st[S_CUR_X], vy - st[S_CUR_Y]
    if vx * vx + vy * vy > 1e-6:
        # Only a physical sideslip: moving backwards is not a slip of pi.
        slip = min(max(wrap_angle(math.atan2(vy, vx) - st[S_PSI_UNWRAP] - tail), -MAX_SLIP),
                   MAX_SLIP)
        if cp[G_SLIP_FILTER] > 0.0:
            # Complementary filter: the quasi-steady slip of the path's turn (eq. 4,
            # sway row, v' = 0) carries the fast part, free of the velocity
            # estimate's noise; the measured slip corrects it slowly (mismatch).
            model = -cp[G_SWAY_TIME] * ref[k, RR]
            st[S_SLIP_CORR] += cp[G_H] / (cp[G_SLIP_FILTER] + cp[G_H]) * (
                slip - model - st[S_SLIP_CORR])
            slip = min(max(model + st[S_SLIP_CORR], -MAX_SLIP), MAX_SLIP)
        target = wrap_angle(target - slip)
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
    st[S_PROG_RATE] = 1.0
    if cp[G_REVERSE] == 1.0:
        # The course lies behind: travel tail-first for the whole run (one decision,
        # so no turn of pi later), and the heading turns at most pi/2 to it.  A
        # reference at rest has no course but the direction to it (a point a few
        # millimetres away, any direction): the path heading it will leave along.
        moving = ref[k, VXR] ** 2 + ref[k, VYR] ** 2 >= BRAKE_MIN_SPEED ** 2
        course = _course(st, cp, x, y, ref, k) if moving else ref[k, PSIR]
        if abs(wrap_angle(course - psi)) > HALF_PI:
            st[S_TAIL] = math.pi
    target = _yaw_target(st, cp, x, y, ref, k)
    unwrap_reset(st, S_REF_LAST, S_REF_UNWRAP, target, psi)
    if cp[G_APPROACH_DISTANCE] > 0.0:
        st[S_APPROACH] = 1.0  # `_approach` with approach_once keeps the smaller weight
        _approach(st, cp, x, y, psi, ref, k)
    st[S_DEV_LAST] = wrap_angle(target - _course_base(st, cp, x, y, ref, k))
    st[S_RR_LAST] = ref[k, RR]
    measured = (x, y, psi)
    if cp[G_TD_INIT] == TD_INIT_REFERENCE:
        start = (ref[k, XR], ref[k, YR], st[S_REF_UNWRAP])
    else:
        start = measured
    for c, s in enumerate((SX, SY, SYAW)):
        st[s + V1] = start[c]
        st[s + Z1] = measured[c]


@njit(cache=True, error_model="numpy")
def _observe(st, s, cp, c, y, u):
    """ESO update of one channel from measurement ``y`` and input ``u`` (see `adrc_step`)."""
    z1, z2, z3 = eso_correct(
        st[s + Z1], st[s + Z2], st[s + Z3], y, u, cp[c + AC_B0], cp[G_H], cp[G_ESO_METHOD],
        cp[c + AC_L1], cp[c + AC_L2], cp[c + AC_L3],
    )
    st[s + Z1], st[s + Z2], st[s + Z3] = z1, z2, z3


@njit(cache=True, error_model="numpy")
def _control(st, s, cp, c, v, dv, a_ff, wrap_error):
    """TD toward ``v`` and the feedback law of one channel; its control (eq. 11).

    ``dv`` is added to the TD's rate and ``a_ff`` to the virtual control
    (both zero in the paper's framework).
    """
    v1, v2 = td_update(st[s + V1], st[s + V2], v, cp[c + AC_R0], cp[c + AC_H0],
                       cp[c + AC_TD_H], cp[c + AC_VMAX])
    st[s + V1], st[s + V2] = v1, v2
    e1 = v1 - st[s + Z1]
    if wrap_error:
        e1 = wrap_angle(e1)
    u0 = feedback(e1, v2 + dv - st[s + Z2], cp[c + AC_KP], cp[c + AC_KD], cp[c + AC_LAW],
                  cp[c + AC_A1], cp[c + AC_A2], cp[c + AC_DELTA]) + a_ff
    return (u0 - st[s + Z3]) / cp[c + AC_B0]


@njit(cache=True, error_model="numpy")
def _feedforward_control(st, s, cp, c, pos, vel, acc, wrap_error):
    """Feed-forward tracking: PD on the reference itself plus its acceleration.

    No TD, so no lag; the feedback law (``LAW``) and the ESO are the channel's.
    """
    e1 = pos - st[s + Z1]
    if wrap_error:
        e1 = wrap_angle(e1)
    u0 = feedback(e1, vel - st[s + Z2], cp[c + AC_KP], cp[c + AC_KD], cp[c + AC_LAW],
                  cp[c + AC_A1], cp[c + AC_A2], cp[c + AC_DELTA]) + acc
    return (u0 - st[s + Z3]) / cp[c + AC_B0]


@njit(cache=True, error_model="numpy")
def _yaw_authority(cp, q):
    """Largest yaw acceleration the propellers can give [rad/s^2], as the law sees it.

    ``b0 * 4 c a``: the yaw moment of eq. (8) with no surge (``c`` the force
    margin ``min(f_max - f_static, f_static - f_min)``, ``a`` the arm) times
    the yaw channel's input gain ``b0`` (1/m33 for ADRC+).
    """
    margin = min(q[F_MAX] - q[F_STATIC], q[F_STATIC] - q[F_MIN])
    return abs(cp[CH_YAW + AC_B0]) * 4.0 * margin * q[A_ARM]


@njit(cache=True, error_model="numpy")
def _yaw_control(st, cp, q, pos, rate, acc, moving):
    """Yaw feed-forward tracking (`_feedforward_control`), with a braking curve.

    With ``G_YAW_BRAKE = beta > 0`` and the PD law the virtual control is
    ``u0 = kd (r_ff + sign(e) w - z2) + acc`` with ``e`` the heading error,
    ``r_ff`` the rate reference and

        w = min(kp/kd |e|, sqrt(2 A |e|) + max(-sign(e) r_ff, 0)),  A = beta b0 4 c a:

    the linear PD ``kp e + kd (r_ff - z2)`` while ``|e|`` is small, and far
    from the target a turn toward it at most ``sqrt(2 A |e|)`` faster than
    the target turns away: the rate from which the heading can still stop
    on the target with the share ``beta`` of the yaw acceleration authority
    (`_yaw_authority`).  Without it the saturated PD overshoots, the LOS
    target swings with the position error it causes, and the heading locks
    into an oscillation far wider than the path's.  ``moving``: the reference
    moves faster than ``BRAKE_MIN_SPEED``; at a standstill reference (station
    keeping) the azimuth target jumps as the robot passes the point, and the
    curve would only slow the turn: the linear PD is used.
    """
    e1 = wrap_angle(pos - st[SYAW + Z1])
    kp, kd = cp[CH_YAW + AC_KP], cp[CH_YAW + AC_KD]
    if moving and cp[G_YAW_BRAKE] > 0.0 and cp[CH_YAW + AC_LAW] == LAW_PD and kd > 0.0:
        beta = cp[G_YAW_BRAKE]
        if cp[G_APPROACH_DISTANCE] > 0.0:
            beta += st[S_APPROACH] * (cp[G_APPROACH_BRAKE] - beta)
        a_brake = beta * _yaw_authority(cp, q)
        w = min(kp / kd * abs(e1),
                math.sqrt(2.0 * a_brake * abs(e1)) + max(-rate * math.copysign(1.0, e1), 0.0))
        u0 = kd * (rate + math.copysign(w, e1) - st[SYAW + Z2]) + acc
        return (u0 - st[SYAW + Z3]) / cp[CH_YAW + AC_B0]
    return _feedforward_control(st, SYAW, cp, CH_YAW, pos, rate, acc, True)


@njit(cache=True, error_model="numpy")
def _speed_margin(st, cp):
    """``G_SPEED_MARGIN``, blended toward ``G_APPROACH_MARGIN`` while approaching."""
    if cp[G_APPROACH_DISTANCE] > 0.0:
        return cp[G_SPEED_MARGIN] + st[S_APPROACH] * (cp[G_APPROACH_MARGIN] - cp[G_SPEED_MARGIN])
    return cp[G_SPEED_MARGIN]


@njit(cache=True, error_model="numpy")
def _approach(st, cp, x, y, psi_c, ref, k):
    """Approach phase (``G_APPROACH_DISTANCE = D > 0``): ``st[S_APPROACH] = 1 - ramp(d, D)``.

    ``d`` [m] is the distance to the reference point: 0 up to ``D / 2``
    (tracking: the tuned ``yaw_brake`` and ``speed_margin``), rising
    linearly to 1 at ``D`` and beyond, where the braking curve's share is
    ``G_APPROACH_BRAKE`` and the speed margin ``G_APPROACH_MARGIN`` (blended
    linearly in between).  Far from the path a heading error closes at
    ``sqrt(2 beta A |e|)``; with a share sized for tracking (0.11) a 0.6 rad
    error closes at 0.06 rad/s and the robot runs beside the path for tens
    of seconds.  With ``G_APPROACH_HEADING = E > 0`` the weight is at least
    ``1 - ramp(|e_psi|, E)``, ``e_psi`` the heading error to the last yaw
    target (the unwrapped heading ``psi_c`` [rad]): a robot that starts on
    the path but pointing away approaches too.  With ``G_APPROACH_ONCE``
    the weight never rises (the phase ends for good at the first handover).
    """
    d = math.sqrt((ref[k, XR] - x) ** 2 + (ref[k, YR] - y) ** 2)
    w = 1.0 - _ramp(d, cp[G_APPROACH_DISTANCE])
    if cp[G_APPROACH_HEADING] > 0.0:
        w = max(w, 1.0 - _ramp(abs(wrap_angle(st[S_REF_UNWRAP] - psi_c)),
                               cp[G_APPROACH_HEADING]))
    if cp[G_APPROACH_ONCE] == 1.0:
        # Hand over once: the weight never rises again, so a later excursion (a corner,
        # a gust) is met with the tracking gains, not the approach's large brake.
        w = min(w, st[S_APPROACH])
    st[S_APPROACH] = w


@njit(cache=True, error_model="numpy")
def _shape_demand(st, cp, q, tau_u, tau_r, target, psi_c, c, s, v_ref):
    """ADRC+ demand shaping before the allocator; returns ``(tau_u, tau_r)``.

    Surge gate: forward surge is multiplied by ``max(cos(e_psi), 0)^n`` with
    ``e_psi`` the heading error, so the robot does not speed away while it
    cannot yet point where it must go.  Speed margin: no forward surge while
    the ESOs' speed estimate along the heading exceeds the reference speed
    ``v_ref`` [m/s] by more than ``G_SPEED_MARGIN``; with the speed gate
    (``G_SPEED_GATE = m > 0``) that cap is multiplied by
    ``max(cos(e_psi), 0)^m``: while the heading is far from its target the
    robot slows to a speed at which the yaw rate it can reach turns it on a
    small radius (gating the force alone does not: with d11 = 0.14 N s/m a
    few hundredths of a newton keep it at 0.2 m/s).  Yaw priority: the yaw
    moment takes the allocator's margin first (eq. 8's proportional scaling
    shrinks it together with surge) and surge gets what is left.
    """
    # "Forward" is the travel direction: tail-first (st[S_TAIL] = pi) it is -surge.
    fwd = -1.0 if st[S_TAIL] != 0.0 else 1.0
    tau_u *= fwd
    if tau_u > 0.0 and cp[G_SURGE_GATE] > 0.0:
        g = max(math.cos(wrap_angle(target - psi_c)), 0.0)
        tau_u *= g ** cp[G_SURGE_GATE]
    if cp[G_SPEED_GATE] > 0.0 and cp[G_SPEED_MARGIN] > 0.0:
        # Gated cap, enforced by braking (the X channel's velocity gain kd / b0 on
        # the excess): coasting alone takes m11/d11 = 29 s to shed speed.
        u_est = fwd * (st[SX + Z2] * c + st[SY + Z2] * s)
        cap = (v_ref + _speed_margin(st, cp)) * max(math.cos(wrap_angle(target - psi_c)),
                                                    0.0) ** cp[G_SPEED_GATE]
        if u_est > cap:
            tau_u = min(tau_u, cp[CH_X + AC_KD] * (cap - u_est) / abs(cp[CH_X + AC_B0]))
    elif tau_u > 0.0 and cp[G_SPEED_MARGIN] > 0.0:
        u_est = fwd * (st[SX + Z2] * c + st[SY + Z2] * s)
        if u_est > v_ref + _speed_margin(st, cp):
            tau_u = 0.0
    tau_u *= fwd
    if cp[G_YAW_PRIORITY] == 1.0:
        margin = 4.0 * min(q[F_MAX] - q[F_STATIC], q[F_STATIC] - q[F_MIN])  # eq. 8: |tu| + |tr|/a
        r_lim = margin * q[A_ARM]
        tau_r = min(max(tau_r, -r_lim), r_lim)
        u_lim = margin - abs(tau_r) / q[A_ARM]
        tau_u = min(max(tau_u, -u_lim), u_lim)
    return tau_u, tau_r


@njit(cache=True, error_model="numpy")
def _course_base(st, cp, x, y, ref, k):
    """What `_target_rate` differentiates analytically [rad]: with the current
    observer the course through the water on the path, ``atan2(v_r - v_c)``
    (`guidance.water_course_rate`), else the path heading."""
    if _current_on(cp):
        return math.atan2(ref[k, VYR] - st[S_CUR_Y], ref[k, VXR] - st[S_CUR_X]) + st[S_TAIL]
    return ref[k, PSIR] + st[S_TAIL]


@njit(cache=True, error_model="numpy")
def _target_rate(st, cp, q, target, x, y, ref, k):
    """Rate reference of the yaw feed-forward [rad/s].

    The path heading rate ``r_r``, or with the current observer the rate of
    the course through the water on the path (`guidance.water_course_rate`:
    the path's curvature and the changing crab angle the current asks for),
    as ``r_r`` plus what the current estimate changes in that rate;
    plus (``G_TARGET_RATE > 0``) the filtered rate at which the target turns
    relative to that (`_course_base`; LOS correction, sideslip): without it
    the PD lags that part by kd/kp times its rate.
    """
    rate = ref[k, RR]
    if cp[G_SLIP_RATE_FF] == 1.0 and cp[G_SIDESLIP] == 1.0:
        # The compensation steers heading = course + sway_time r (slip -sway_time r);
        # rr' clipped to the yaw authority like the acceleration feed-forward (a
        # jump in rr would be one period's spike).
        lim = _yaw_authority(cp, q)
        rate += cp[G_SWAY_TIME] * min(max(st[S_RR_ACC], -lim), lim)
    if _current_on(cp):
        # What the current adds: exactly r_r with no estimate, whatever the row's r_r.
        rate += (water_course_rate(ref, k, st[S_CUR_X], st[S_CUR_Y], st[S_CUR_DX], st[S_CUR_DY])
                 - water_course_rate(ref, k, 0.0, 0.0, 0.0, 0.0))
    if cp[G_TARGET_RATE] > 0.0:
        dev = wrap_angle(target - _course_base(st, cp, x, y, ref, k))
        step = wrap_angle(dev - st[S_DEV_LAST])
        st[S_DEV_LAST] = dev
        st[S_DEV_RATE] = filtered_rate(0.0, step, st[S_DEV_RATE], cp[G_H], cp[G_TARGET_RATE])
        rate += st[S_DEV_RATE]
    return rate


@njit(cache=True, error_model="numpy")
def _path_yaw_accel(st, cp, q, ref, k):
    """Acceleration feed-forward of the yaw law [rad/s^2] (0 unless ``G_YAW_ACCEL_FF``).

    The path heading's acceleration, the backward difference of its rate
    ``rr`` over one period (the reference row holds no jerk), clipped to the
    yaw authority (`_yaw_authority`) so that a jump in ``rr`` is one
    saturated step, not a spike.
    """
    st[S_RR_ACC] = (ref[k, RR] - st[S_RR_LAST]) / cp[G_H]
    st[S_RR_LAST] = ref[k, RR]
    if cp[G_YAW_ACCEL_FF] != 1.0:
        return 0.0
    lim = _yaw_authority(cp, q)
    return min(max(st[S_RR_ACC], -lim), lim)


@njit(cache=True, error_model="numpy")
def _ramp(value, limit):
    """1 up to half of ``limit``, falling linearly to 0 at ``limit``."""
    return min(max(2.0 - 2.0 * value / limit, 0.0), 1.0)


@njit(cache=True, error_model="numpy")
def progress_row(st, cp, x, y, psi_c, ref, k, row):
    """Write into ``row`` (shape (1, N_REF)) the reference row at the governed path parameter.

    Path following in the ADRC spirit: the reference does not run on the clock
    but on a path time ``tau = t - lag`` whose rate ``sigma`` the controller
    sets from what the robot can follow:

        sigma* = s_min + g_d g_psi (min(1 + lag / T_c, sigma_max) - s_min)
        g_d = ramp(d, D),  g_psi = ramp(|e_psi|, E)

    with ``d`` [m] the distance from the robot to the reference point at
    ``tau``, ``e_psi`` the heading error to the last yaw target, ``ramp(v, L)``
    1 up to ``L / 2`` and falling linearly to 0 at ``L``: the reference waits
    for a robot that fell behind (``D = G_PROGRESS_DISTANCE``) and for a
    heading that the yaw authority cannot turn in time (``E =
    G_PROGRESS_HEADING``, at a corner the path heading steps), and on track
    it makes up the lag in ``T_c = G_PROGRESS_CATCHUP`` [s], at most
    ``sigma_max = G_PROGRESS_MAX`` times the planned speed.  A waiting
    reference creeps on at ``s_min = PROGRESS_MIN`` of the planned speed: its
    velocity keeps the LOS course along the path (the heading turns to the
    path's direction, not to a point it passes by) and the yaw law on its
    braking curve.  ``sigma``
    follows ``sigma*`` through a first-order low-pass (``PROGRESS_FILTER``).
    The row at ``tau`` (linear between the table's rows) is the path's
    geometry there, with the speed scaled by the chain rule: velocity
    ``sigma v``, acceleration ``sigma^2 a + sigma' v``, heading rate
    ``sigma r``.  On track with no lag, ``sigma = 1`` and the row is ``ref[k]``.
    The state keeps ``lag`` [s] (never negative: the reference is never
    ahead of the plan) and ``sigma``.
    """
    h = cp[G_H]
    n = ref.shape[0]
    lag, sig = st[S_PROG_LAG], st[S_PROG_RATE]
    pos = min(max(k - lag / h, 0.0), n - 1.0)
    i0 = min(int(math.floor(pos)), max(n - 2, 0))
    i1 = min(i0 + 1, n - 1)
    f = pos - i0
    for j in range(N_REF):
        row[0, j] = ref[i0, j] + f * (ref[i1, j] - ref[i0, j])
    row[0, PSIR] = ref[i0, PSIR] + f * wrap_angle(ref[i1, PSIR] - ref[i0, PSIR])
    d = math.sqrt((row[0, XR] - x) ** 2 + (row[0, YR] - y) ** 2)
    g = _ramp(d, cp[G_PROGRESS_DISTANCE])
    if cp[G_PROGRESS_HEADING] > 0.0:
        g *= _ramp(abs(wrap_angle(st[S_REF_UNWRAP] - psi_c)), cp[G_PROGRESS_HEADING])
    catch = 1.0 + lag / cp[G_PROGRESS_CATCHUP] if cp[G_PROGRESS_CATCHUP] > 0.0 else 1.0
    goal = PROGRESS_MIN + g * (min(catch, cp[G_PROGRESS_MAX]) - PROGRESS_MIN)
    new = sig + h / (PROGRESS_FILTER + h) * (goal - sig)
    dsig = (new - sig) / h
    st[S_PROG_RATE] = new
    st[S_PROG_LAG] = max(lag + h * (1.0 - new), 0.0)
    vx, vy = row[0, VXR], row[0, VYR]
    row[0, VXR], row[0, VYR] = sig * vx, sig * vy
    row[0, AXR] = sig * sig * row[0, AXR] + dsig * vx
    row[0, AYR] = sig * sig * row[0, AYR] + dsig * vy
    row[0, RR] = sig * row[0, RR]


@njit(cache=True, error_model="numpy")
def adrc_step(st, cp, q, x, y, psi, ref, k, out):
    """One 50 Hz step: `adrc_paper` when no ADRC+ switch is on (``G_PLUS``, set by
    `adrc_configure`), else `adrc_track`, on the governed path parameter's row
    (`progress_row`) when ``G_PROGRESS_DISTANCE > 0``."""
    if cp[G_PLUS] == 0.0:
        adrc_paper(st, cp, q, x, y, psi, ref, k, out)
    elif cp[G_PROGRESS_DISTANCE] > 0.0:
        _progress_step(st, cp, q, x, y, psi, ref, k, out)
    else:
        adrc_track(st, cp, q, x, y, psi, ref, k, out)


@njit(cache=True, error_model="numpy", inline="never")
def _progress_step(st, cp, q, x, y, psi, ref, k, out):
    """`adrc_track` on `progress_row`'s row (kept apart: the view it makes costs the
    clock's path nothing)."""
    # The heading error the governor sees is the last target against this heading.
    psi_c = st[S_PSI_UNWRAP] + wrap_angle(psi - st[S_PSI_LAST])
    row = st[S_PROG_ROW:S_PROG_ROW + N_REF].reshape((1, N_REF))  # a view: no allocation
    progress_row(st, cp, x, y, psi_c, ref, k, row)
    adrc_track(st, cp, q, x, y, psi, row, 0, out)


@njit(cache=True, error_model="numpy")
def adrc_paper(st, cp, q, x, y, psi, ref, k, out):
    """One step of the paper's framework alone (Fig. 3, eq. 9-18): `adrc_track`
    for a configuration with every ADRC+ switch off (``G_PLUS == 0``).

    The same kernels in the same order, so the same forces bit for bit
    (``tests/test_kernel_families.py``), without the ADRC+ branches, which
    cost the paper's loop about a tenth of its speed.
    """
    psi_c = unwrap(st, S_PSI_LAST, S_PSI_UNWRAP, psi)
    textbook = cp[G_ESO_METHOD] == ESO_TEXTBOOK
    if not textbook:
        _observe_all(st, cp, x, y, psi_c)
    target = yaw_reference(cp[G_YAW_MODE], cp[G_LOS_GAIN], x, y, ref, k)
    if cp[G_SIDESLIP] == 1.0:
        target = _steer_course(st, cp, ref, k, target, 0.0)
    ref_c = unwrap(st, S_REF_LAST, S_REF_UNWRAP, target)
    tau_x, tau_y = _xy_control(st, cp, ref, k)
    tau_r = _control(st, SYAW, cp, CH_YAW, ref_c, 0.0, 0.0, True)  # eq. 17-18
    tu_app, tr_app = allocate_outputs(tau_x, tau_y, tau_r, psi, target, q, out)
    _eso_input(st, cp, psi, tau_x, tau_y, tau_r, tu_app, tr_app)
    if textbook:
        _observe_all(st, cp, x, y, psi_c)


@njit(cache=True, error_model="numpy")
def _observe_all(st, cp, x, y, psi_c):
    """The three ESOs on the measured pose and last input (eq. 9-10, 14-15, 17-18)."""
    _observe(st, SX, cp, CH_X, x, st[S_UX])
    _observe(st, SY, cp, CH_Y, y, st[S_UY])
    _observe(st, SYAW, cp, CH_YAW, psi_c, st[S_UR])


@njit(cache=True, error_model="numpy")
def _xy_control(st, cp, ref, k):
    """The X and Y channels' controls ``(tau_x, tau_y)`` [N] (eq. 11-13), or feed-forward
    tracking of the reference (``G_FEEDFORWARD``)."""
    if cp[G_FEEDFORWARD] == 1.0:
        return (_feedforward_control(st, SX, cp, CH_X, ref[k, XR], ref[k, VXR], ref[k, AXR],
                                     False),
                _feedforward_control(st, SY, cp, CH_Y, ref[k, YR], ref[k, VYR], ref[k, AYR],
                                     False))
    return (_control(st, SX, cp, CH_X, ref[k, XR], 0.0, 0.0, False),
            _control(st, SY, cp, CH_Y, ref[k, YR], 0.0, 0.0, False))


@njit(cache=True, error_model="numpy")
def _eso_input(st, cp, psi, tau_x, tau_y, tau_r, tu_app, tr_app):
    """The input the ESOs see next step: the commanded controls, or (``INPUT_APPLIED``)
    what the allocator delivers, projected on X and Y (eq. 10, 15)."""
    if cp[G_ESO_INPUT] == INPUT_COMMANDED:
        st[S_UX], st[S_UY], st[S_UR] = tau_x, tau_y, tau_r
    else:
        st[S_UX], st[S_UY], st[S_UR] = math.cos(psi) * tu_app, math.sin(psi) * tu_app, tr_app


@njit(cache=True, error_model="numpy")
def adrc_track(st, cp, q, x, y, psi, ref, k, out):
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
        allocator's scale and the yaw reference.

    Notes
    -----
    Which measurement and input the ESOs use at step k (``G_ESO_METHOD``),
    with ``y_k`` the pose measured at step k and ``u_k`` the input computed
    at step k:

    - ``ESO_ZOH``, ``ESO_EULER``: the ESOs first take ``y_k`` and
      ``u_{k-1}`` (the input held over the last period) to form the
      estimate ``z_k``; the law then uses ``z_k``.
    - ``ESO_TEXTBOOK``: the law uses ``z_k``, the estimate formed at step
      k-1 (from ``y_{k-1}`` and ``u_{k-1}``); the ESOs then advance by
      forward Euler with ``y_k`` and ``u_k`` to ``z_{k+1}``: the order of
      most ADRC papers' code, which leaves the law one measurement behind.
    """
    psi_c = unwrap(st, S_PSI_LAST, S_PSI_UNWRAP, psi)
    if cp[G_APPROACH_DISTANCE] > 0.0:
        _approach(st, cp, x, y, psi_c, ref, k)
    textbook = cp[G_ESO_METHOD] == ESO_TEXTBOOK
    if not textbook:
        _observe_all(st, cp, x, y, psi_c)
    if _current_on(cp):
        cx, cy, st[S_CUR_E] = current_observe(
            st[S_CUR_X], st[S_CUR_Y], st[S_CUR_E], st[SX + Z2], st[SY + Z2], psi_c,
            st[SYAW + Z2], cp[G_CURRENT_GAIN], cp[G_CURRENT_MAX], cp[G_SWAY_TIME],
            cp[G_CURRENT_FILTER], cp[G_H])
        st[S_CUR_DX], st[S_CUR_DY] = (cx - st[S_CUR_X]) / cp[G_H], (cy - st[S_CUR_Y]) / cp[G_H]
        st[S_CUR_X], st[S_CUR_Y] = cx, cy
    ky = k
    if cp[G_YAW_PREVIEW] > 0.0:
        ky = min(k + int(round(cp[G_YAW_PREVIEW] / cp[G_H])), ref.shape[0] - 1)
    target = _yaw_target(st, cp, x, y, ref, ky)
    ref_c = unwrap(st, S_REF_LAST, S_REF_UNWRAP, target)
    tau_x, tau_y = _xy_control(st, cp, ref, k)
    if cp[G_YAW_FF] == 1.0:
        acc = _path_yaw_accel(st, cp, q, ref, ky)
        rate = _target_rate(st, cp, q, target, x, y, ref, ky)
        tau_r = _yaw_control(st, cp, q, ref_c, rate, acc,
                             ref[k, VXR] ** 2 + ref[k, VYR] ** 2 > BRAKE_MIN_SPEED ** 2)
    else:
        tau_r = _control(st, SYAW, cp, CH_YAW, ref_c, 0.0, 0.0, True)  # eq. 17-18
    c, s = math.cos(psi), math.sin(psi)
    tau_u = tau_x * c + tau_y * s  # eq. 16
    v_ref = math.sqrt(ref[k, VXR] ** 2 + ref[k, VYR] ** 2)
    tu_s, tr_s = _shape_demand(st, cp, q, tau_u, tau_r, target, psi_c, c, s, v_ref)
    if tu_s == tau_u and tr_s == tau_r:
        tu_app, tr_app = allocate_outputs(tau_x, tau_y, tau_r, psi, target, q, out)
    else:
        g = tu_s / tau_u if tau_u != 0.0 else 0.0  # shaping scales surge: scale X and Y alike
        tu_app, tr_app = allocate_outputs(g * tau_x, g * tau_y, tr_s, psi, target, q, out)
        # Report the shaping as saturation: the delivered share of the demand.
        need = abs(tau_u) + abs(tau_r) / q[A_ARM]
        if need > 0.0:
            out[O_SCALE] = min(out[O_SCALE], (abs(tu_s) + abs(tr_s) / q[A_ARM]) / need)
        out[O_TAU_U_DEM], out[O_TAU_R_DEM] = tau_u, tau_r
    _eso_input(st, cp, psi, tau_x, tau_y, tau_r, tu_app, tr_app)
    if textbook:
        _observe_all(st, cp, x, y, psi_c)


@njit(cache=True, error_model="numpy")
def adrc_diag(st, out):
    """TD outputs, ESO estimates and unwrapped psi into ``out[O_DIAG:]`` (for traces)."""
    for c, s in enumerate((SX, SY, SYAW)):
        d = O_DIAG + _D_TD[c]
        out[d], out[d + 1] = st[s + V1], st[s + V2]
        d = O_DIAG + _D_ESO[c]
        out[d], out[d + 1], out[d + 2] = st[s + Z1], st[s + Z2], st[s + Z3]
    out[O_DIAG + _D_PSI] = st[S_PSI_UNWRAP]
