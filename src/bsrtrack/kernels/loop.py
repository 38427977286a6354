"""The closed loop: camera, controller at its own rate, ZOH, propellers, RK4 plant.

``run_closed_loop`` serves a single simulation (with a trace) and every run
of a batch (metrics only, or a decimated trace).  A control period is
``camera_measure``, the controller, then ``finish_period`` (metrics, plant,
trace row, divergence check) on one work vector (``WORK``); a loop driven
from Python (``bsrtrack.simulation.run_python_loop``, for a controller that
is not compiled, such as the NMPC) calls the same two kernels around its
controller, so both loops share every line but the controller call.

The simulation vector ``sp`` follows ``SIM`` (built by
``bsrtrack.simulation.scenario_vectors``); trace rows follow ``TRACE``.  A
run ends with an outcome code (``OUTCOME_*``).
"""

import math

import numpy as np
from numba import njit

from .actuators import actuator_substep, actuators_ideal
from .camera import N_CAMERA_STATE, camera_measure
from .common import SALT_CAMERA, SALT_CURRENT, _mix64, stream_key
from .controllers import (
    N_CTRL_STATE,
    controller_diag,
    controller_failures,
    controller_reset,
    controller_scratch,
    controller_step,
)
from .environment import N_CURRENT_STATE, current_update, disturbance_forces
from .layout import Layout
from .metrics import (  # noqa: F401
    M_DIVERGED_T,
    M_NMPC_FAILED,
    M_STEPS_DONE,
    METRIC_NAMES,
    N_ACC,
    N_MET,
    metrics_configure,
    metrics_finalize,
    metrics_reset,
    metrics_update,
)
from .model import STATE, rk4_step
from .outputs import (
    DIAG_NAMES,
    N_CTRL_OUT,
    N_DIAG,
    O_DIAG,
    O_F1,
    O_PSI_D,
    O_SCALE,
    O_TAU_R,
    O_TAU_R_DEM,
    O_TAU_U,
    O_TAU_U_DEM,
)
from .reference import PSIR, VXR, VYR, XR, YR
from .thrust import A_ARM, F_STATIC, wrench_kernel

SIM = Layout("simulation", [
    "h",                 # control period [s]
    "substeps",          # RK4 steps per period
    "n_steps",           # control periods to run
    "ss_start",          # first period of the final (steady) window
    "rec_every",         # record every n-th period (0: none)
    "settle_tol",        # [m] threshold of the settling time
    "diverge_distance",  # [m] farther than this from the reference: diverged
    "diverge_speed",     # [m/s, rad/s] faster than this (u, v or r): diverged
    "settle_band",       # [m] band of the settle time
    "settle_hold",       # [s] how long e_d must stay in it
    "lost_distance",     # [m] e_d above this is off the path
])
SP_H, SP_SUBSTEPS, SP_N_STEPS, SP_SS_START, SP_REC_EVERY, SP_SETTLE_TOL = SIM.at(
    "h substeps n_steps ss_start rec_every settle_tol")
SP_DIV_DIST, SP_DIV_SPEED = SIM.at("diverge_distance diverge_speed")
SP_SETTLE_BAND, SP_SETTLE_HOLD, SP_LOST = SIM.at("settle_band settle_hold lost_distance")
N_SIM = SIM.size

#: How a run ended (the loop's return value).  ``OUTCOME_NAMES[code]``.
OUTCOME_COMPLETED, OUTCOME_NONFINITE, OUTCOME_OUT_OF_BOUNDS, OUTCOME_CONTROLLER_ERROR = range(4)
OUTCOME_NAMES = ("completed", "nonfinite", "out_of_bounds", "controller_error")
RUNNING = -1  # `finish_period`: the run goes on

# Trace columns, one row per recorded control period.
TRACE = Layout("trace", [
    "t", "x", "y", "psi", "u", "v", "r", "xr", "yr", "psi_r", "vxr", "vyr", "psi_d",
    *DIAG_NAMES,
    "tau_u_dem", "tau_r_dem", "tau_u", "tau_r", "f1", "f2", "f3", "f4", "scale",
    "tau_du", "tau_dv", "tau_dr", "e_d", "e_theta",
    "f1_act", "f2_act", "f3_act", "f4_act", "vcx", "vcy", "x_meas", "y_meas", "psi_meas",
])
TRACE_NAMES = TRACE.names
N_TRACE = TRACE.size
T_T, T_XR, T_YR, T_PSI_R, T_VXR, T_VYR, T_PSI_D = TRACE.at("t xr yr psi_r vxr vyr psi_d")
T_TAU_U_DEM, T_TAU_R_DEM, T_TAU_U, T_TAU_R, T_SCALE, T_E_D, T_E_THETA, T_VCX, T_VCY = TRACE.at(
    "tau_u_dem tau_r_dem tau_u tau_r scale e_d e_theta vcx vcy")
# Blocks the recorder copies element by element, in the order of their source.
T_STATE = TRACE.block(STATE.names)
T_DIAG = TRACE.block(DIAG_NAMES)
T_F = TRACE.block("f1 f2 f3 f4")
T_F_ACT = TRACE.block("f1_act f2_act f3_act f4_act")
T_TAU_D = TRACE.block("tau_du tau_dv tau_dr")
T_MEAS = TRACE.block("x_meas y_meas psi_meas")


@njit(cache=True, error_model="numpy")
def stream_keys(seed):
    """Keys of a run's random streams: disturbance forces, camera, current."""
    key = stream_key(seed)
    return key, _mix64(key ^ np.uint64(SALT_CAMERA)), _mix64(key ^ np.uint64(SALT_CURRENT))


@njit(cache=True, error_model="numpy", inline="always")
def advance_period(x, cmd, p, q, dp, ap, cur, fa, key_d, key_c, k, t, h, n_sub, tau_d):
    """Integrate the plant over control period ``k`` with the commanded forces held.

    Disturbance forces and the current are drawn for the period; per substep
    the propellers (``fa``, delivered forces) move toward ``cmd`` and RK4
    integrates eq. (3)-(4) with the delivered wrench (eq. 5) plus the
    disturbance.  Returns the current ``(vcx, vcy)``; ``tau_d`` receives the
    disturbance force.
    """
    disturbance_forces(dp, key_d, k, t, tau_d)
    vcx, vcy = current_update(dp, cur, key_c, k, h)
    dt = h / n_sub
    ideal = actuators_ideal(ap)
    if ideal:
        for i in range(4):
            fa[i] = cmd[i]
        tu, tr = wrench_kernel(fa, q[A_ARM])
    for s in range(n_sub):
        if not ideal:
            actuator_substep(fa, cmd, ap, t + s * dt, dt)
            tu, tr = wrench_kernel(fa, q[A_ARM])
        rk4_step(x, tu + tau_d[0], tau_d[1], tr + tau_d[2], p, dt, vcx, vcy)
    return vcx, vcy


@njit(cache=True, error_model="numpy")
def record_row(rec, i, t, x, ref, k, out, tau_d, ed, eth, fa, vcx, vcy, pose):
    """Write trace row ``i`` (columns of ``TRACE``), field by field."""
    rec[i, T_T] = t
    for j in range(6):
        rec[i, T_STATE + j] = x[j]
    rec[i, T_XR], rec[i, T_YR], rec[i, T_PSI_R] = ref[k, XR], ref[k, YR], ref[k, PSIR]
    rec[i, T_VXR], rec[i, T_VYR] = ref[k, VXR], ref[k, VYR]
    rec[i, T_PSI_D] = out[O_PSI_D]
    for j in range(N_DIAG):
        rec[i, T_DIAG + j] = out[O_DIAG + j]
    rec[i, T_TAU_U_DEM], rec[i, T_TAU_R_DEM] = out[O_TAU_U_DEM], out[O_TAU_R_DEM]
    rec[i, T_TAU_U], rec[i, T_TAU_R] = out[O_TAU_U], out[O_TAU_R]
    for j in range(4):
        rec[i, T_F + j] = out[O_F1 + j]
        rec[i, T_F_ACT + j] = fa[j]
    rec[i, T_SCALE] = out[O_SCALE]
    for j in range(3):
        rec[i, T_TAU_D + j] = tau_d[j]
        rec[i, T_MEAS + j] = pose[j]
    rec[i, T_E_D], rec[i, T_E_THETA] = ed, eth
    rec[i, T_VCX], rec[i, T_VCY] = vcx, vcy


@njit(cache=True, error_model="numpy", inline="always")
def check_state(x, ref, k, max_distance, max_speed):
    """``RUNNING`` while the state is sound, else how the run diverged.

    Diverged: a non-finite state (``OUTCOME_NONFINITE``), or a position
    farther than ``max_distance`` [m] from reference row ``k`` or a body
    velocity ``u, v, r`` beyond ``max_speed`` (``OUTCOME_OUT_OF_BOUNDS``).
    """
    ex, ey = x[0] - ref[k, XR], x[1] - ref[k, YR]
    # Comparisons are False for NaN, so one test passes only a sound state.
    if (ex * ex + ey * ey <= max_distance * max_distance and abs(x[3]) <= max_speed
            and abs(x[4]) <= max_speed and abs(x[5]) <= max_speed and math.isfinite(x[2])):
        return RUNNING
    for i in range(6):
        if not math.isfinite(x[i]):
            return OUTCOME_NONFINITE
    return OUTCOME_OUT_OF_BOUNDS


# One work vector holds a run's mutable state, so the loop needs no allocation.
WORK = Layout("loop work", [
    ("x", 7),  # the plant state (+1 spare)
    ("out", N_CTRL_OUT), ("tau_d", 3), ("pose", 3),
    ("cs", N_CAMERA_STATE), ("cur", N_CURRENT_STATE), ("fa", 4), ("acc", N_ACC),
    ("xs", 6),  # the state at the start of the period, for the trace
    # Last: a controller that needs scratch (`controller_scratch`) gets the
    # slots appended after it.
    ("st", N_CTRL_STATE),
])
W_X, W_ST, W_OUT, W_TAU_D, W_POSE, W_CS, W_CUR, W_FA, W_ACC, W_XS = WORK.at(
    "x st out tau_d pose cs cur fa acc xs")
N_WORK = WORK.size


def new_work(x0, q):
    """A run's work vector at its start: state ``x0``, propellers at ``f_static``."""
    work = np.zeros(N_WORK)
    work[W_X:W_X + 6] = x0
    work[W_FA:W_FA + 4] = q[F_STATIC]  # propellers spin at f_static before the start
    return work


@njit(cache=True, error_model="numpy", inline="always")
def finish_period(work, p, q, dp, ap, ref, sp, key_d, key_c, k, rec, met):
    """The part of control period ``k`` after the controller: every loop runs this.

    With the controller's outputs in ``work[W_OUT:]`` (internals filled when
    the period is recorded): the metrics, the plant over the period, the
    trace row, then the divergence check.  Returns ``RUNNING`` or the
    outcome that ends the run (``met[M_DIVERGED_T]`` then says when).
    """
    h = sp[SP_H]
    t = k * h
    rec_every = int(sp[SP_REC_EVERY])
    x = work[W_X:W_X + 6]
    out = work[W_OUT:W_OUT + N_CTRL_OUT]
    tau_d = work[W_TAU_D:W_TAU_D + 3]
    fa = work[W_FA:W_FA + 4]
    ed, eth = metrics_update(work[W_ACC:W_ACC + N_ACC], x, ref, k, out, t, h,
                             int(sp[SP_SS_START]), sp[SP_SETTLE_TOL], q[F_STATIC])
    n_sub = int(sp[SP_SUBSTEPS])
    cur = work[W_CUR:W_CUR + N_CURRENT_STATE]
    if rec_every > 0 and k % rec_every == 0:
        # The period's disturbance and current are recorded with it.
        xs = work[W_XS:W_XS + 6]
        for i in range(6):
            xs[i] = x[i]
        vcx, vcy = advance_period(x, out, p, q, dp, ap, cur, fa, key_d, key_c, k, t, h, n_sub,
                                  tau_d)
        record_row(rec, k // rec_every, t, xs, ref, k, out, tau_d, ed, eth, fa, vcx, vcy,
                   work[W_POSE:W_POSE + 3])
    else:
        advance_period(x, out, p, q, dp, ap, cur, fa, key_d, key_c, k, t, h, n_sub, tau_d)
    code = check_state(x, ref, k, sp[SP_DIV_DIST], sp[SP_DIV_SPEED])
    if code != RUNNING:
        met[M_DIVERGED_T] = (k + 1) * h
    return code


@njit(cache=True, error_model="numpy")
def run_closed_loop(x0, p, q, dp, cam, ap, ref, cp, sp, seed, rec, met):
    """Simulate one closed-loop run.

    Parameters
    ----------
    x0 : ndarray, shape (6,)
        Initial plant state ``[x, y, psi, u, v, r]``.
    p, q, dp, cam, ap : ndarray
        Plant, allocator, disturbance, camera and propeller vectors
        (``PLANT``, ``THRUSTERS``, ``DISTURBANCE``, ``CAMERA``, ``PROPELLERS``).
    ref : ndarray, shape (n_steps, N_REF)
        Reference rows at the control instants.
    cp : ndarray
        Controller parameters (the table of its ``type``).
    sp : ndarray, shape (N_SIM,)
        Simulation vector (``SIM``).
    seed : int
        Seed of the run's random streams.
    rec : ndarray, shape (n_rec, N_TRACE)
        Trace rows, one every ``sp[SP_REC_EVERY]`` periods (0: none).
    met : ndarray, shape (N_MET,)
        Receives the metrics.

    Returns
    -------
    int
        ``OUTCOME_COMPLETED``, or the outcome that ended the run early
        (``OUTCOME_NONFINITE``, ``OUTCOME_OUT_OF_BOUNDS``,
        ``OUTCOME_CONTROLLER_ERROR`` for an unknown controller type); the
        metrics then cover the periods done and ``M_DIVERGED_T`` says when
        the plant diverged.
    """
    work = np.zeros(N_WORK + controller_scratch(cp))
    work[W_X:W_X + 6] = x0
    work[W_FA:W_FA + 4] = q[F_STATIC]  # as in `new_work`
    return _loop(work, p, q, dp, cam, ap, ref, cp, sp, seed, rec, met)


@njit(cache=True, error_model="numpy", _nrt=False)
def _loop(work, p, q, dp, cam, ap, ref, cp, sp, seed, rec, met):
    # Compiled without the runtime's reference counting: every call below
    # would otherwise increment and decrement each array argument
    # atomically, a third of the loop's time, and a point of contention
    # between threads sharing an array.
    n_steps = int(sp[SP_N_STEPS])
    rec_every = int(sp[SP_REC_EVERY])
    key_d, key_cam, key_c = stream_keys(seed)
    x = work[W_X:W_X + 6]
    st = work[W_ST:]  # the state and any scratch after it
    out = work[W_OUT:W_OUT + N_CTRL_OUT]
    pose = work[W_POSE:W_POSE + 3]
    cs = work[W_CS:W_CS + N_CAMERA_STATE]
    metrics_reset(work[W_ACC:W_ACC + N_ACC])
    metrics_configure(work[W_ACC:W_ACC + N_ACC], sp[SP_SETTLE_BAND], sp[SP_SETTLE_HOLD],
                      sp[SP_LOST])
    met[M_DIVERGED_T] = np.nan
    outcome = OUTCOME_COMPLETED
    k_done = 0
    for k in range(n_steps):
        camera_measure(cam, cs, x, k, key_cam, pose)
        if k == 0 and not controller_reset(st, cp, pose[0], pose[1], pose[2], ref, k):
            outcome = OUTCOME_CONTROLLER_ERROR
            break
        controller_step(st, cp, q, pose[0], pose[1], pose[2], ref, k, out)
        if rec_every > 0 and k % rec_every == 0:
            controller_diag(st, cp, out)
        code = finish_period(work, p, q, dp, ap, ref, sp, key_d, key_c, k, rec, met)
        k_done = k + 1
        if code != RUNNING:
            outcome = code
            break
    metrics_finalize(work[W_ACC:W_ACC + N_ACC], met, k_done, int(sp[SP_SS_START]), sp[SP_H])
    if k_done > 0:
        met[M_NMPC_FAILED] = controller_failures(st, cp)
    return outcome
