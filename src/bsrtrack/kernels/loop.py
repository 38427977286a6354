"""The closed loop: camera, controller at its own rate, ZOH, propellers, RK4 plant.

``run_closed_loop`` serves a single simulation (with a trace) and every run
of a batch (metrics only, or a decimated trace).  Its parts are kernels of
their own (``camera_measure``, ``controller_step``, ``advance_period``,
``metrics_update``, ``record_row``) so that a loop driven from Python (for a
controller that is not compiled, such as the NMPC) runs the same code.

Simulation vector ``sp`` (``SP_*``) is built by ``bsrtrack.simulation``.
"""

import math

import numpy as np
from numba import njit

from .actuators import actuator_substep, actuators_ideal
from .camera import N_CAMERA_STATE, camera_measure
from .common import SALT_CAMERA, SALT_CURRENT, _mix64, stream_key
from .controllers import N_CTRL_STATE, controller_diag, controller_reset, controller_step
from .environment import N_CURRENT_STATE, current_update, disturbance_forces
from .metrics import (  # noqa: F401
    M_DIVERGED_T,
    M_STEPS_DONE,
    METRIC_NAMES,
    N_ACC,
    N_MET,
    metrics_finalize,
    metrics_reset,
    metrics_update,
)
from .model import rk4_step
from .reference import PSIR, VXR, VYR, XR, YR
from .thrust import A_ARM, F_STATIC, wrench_kernel
from .tracking import (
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

SP_H, SP_SUBSTEPS, SP_N_STEPS, SP_SS_START, SP_REC_EVERY = range(5)
SP_SETTLE_TOL, SP_DIV_POS, SP_DIV_VEL = 5, 6, 7
N_SIM = 8

DIAG_NAMES = ("td_x1", "td_x2", "td_y1", "td_y2", "td_psi1", "td_psi2",
              "eso_x1", "eso_x2", "eso_x3", "eso_y1", "eso_y2", "eso_y3",
              "eso_psi1", "eso_psi2", "eso_psi3", "psi_unwrapped")
assert len(DIAG_NAMES) == N_DIAG

# Trace columns, one row per recorded control period.
TRACE_NAMES = (
    ("t", "x", "y", "psi", "u", "v", "r", "xr", "yr", "psi_r", "vxr", "vyr", "psi_d")
    + DIAG_NAMES
    + ("tau_u_dem", "tau_r_dem", "tau_u", "tau_r", "f1", "f2", "f3", "f4", "scale",
       "tau_du", "tau_dv", "tau_dr", "e_d", "e_theta",
       "f1_act", "f2_act", "f3_act", "f4_act", "vcx", "vcy", "x_meas", "y_meas", "psi_meas")
)
N_TRACE = len(TRACE_NAMES)
_C_DIAG = 13
_C_TAIL = _C_DIAG + N_DIAG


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
    """Write trace row ``i`` (columns of TRACE_NAMES), element by element."""
    rec[i, 0] = t
    for j in range(6):
        rec[i, 1 + j] = x[j]
    rec[i, 7], rec[i, 8], rec[i, 9] = ref[k, XR], ref[k, YR], ref[k, PSIR]
    rec[i, 10], rec[i, 11] = ref[k, VXR], ref[k, VYR]
    rec[i, 12] = out[O_PSI_D]
    for j in range(N_DIAG):
        rec[i, _C_DIAG + j] = out[O_DIAG + j]
    c = _C_TAIL
    rec[i, c], rec[i, c + 1] = out[O_TAU_U_DEM], out[O_TAU_R_DEM]
    rec[i, c + 2], rec[i, c + 3] = out[O_TAU_U], out[O_TAU_R]
    for j in range(4):
        rec[i, c + 4 + j] = out[O_F1 + j]
        rec[i, c + 14 + j] = fa[j]
    rec[i, c + 8] = out[O_SCALE]
    for j in range(3):
        rec[i, c + 9 + j] = tau_d[j]
        rec[i, c + 20 + j] = pose[j]
    rec[i, c + 12], rec[i, c + 13] = ed, eth
    rec[i, c + 18], rec[i, c + 19] = vcx, vcy


@njit(cache=True, error_model="numpy")
def diverged(x, div_pos, div_vel):
    """True for a non-finite or absurd state."""
    return not (abs(x[0]) < div_pos and abs(x[1]) < div_pos and abs(x[3]) < div_vel
                and abs(x[4]) < div_vel and abs(x[5]) < div_vel and math.isfinite(x[2]))


@njit(cache=True, error_model="numpy")
def run_closed_loop(x0, p, q, dp, cam, ap, ref, cp, sp, seed, rec, met):
    """Simulate one closed-loop run.

    Parameters
    ----------
    x0 : ndarray, shape (6,)
        Initial plant state ``[x, y, psi, u, v, r]``.
    p, q, dp, cam, ap : ndarray
        Plant, allocator, disturbance, camera and propeller vectors.
    ref : ndarray, shape (n_steps, N_REF)
        Reference rows at the control instants.
    cp : ndarray
        Controller parameters (``cp[0]`` the type).
    sp : ndarray, shape (N_SIM,)
        Simulation vector.
    seed : int
        Seed of the run's random streams.
    rec : ndarray, shape (n_rec, N_TRACE)
        Trace rows, one every ``sp[SP_REC_EVERY]`` periods (0: none).
    met : ndarray, shape (N_MET,)
        Receives the metrics.

    Returns
    -------
    bool
        False when the run diverged; the metrics then cover the periods
        done and ``M_DIVERGED_T`` says when.
    """
    work = np.zeros(N_WORK)
    work[W_X:W_X + 6] = x0
    work[W_FA:W_FA + 4] = q[F_STATIC]  # propellers spin at f_static before the start
    return _loop(work, p, q, dp, cam, ap, ref, cp, sp, seed, rec, met)


# One work vector holds a run's mutable state, so the loop needs no allocation.
W_X = 0
W_ST = W_X + 7  # (+1: a copy of the state for the trace)
W_OUT = W_ST + N_CTRL_STATE
W_TAU_D = W_OUT + N_CTRL_OUT
W_POSE = W_TAU_D + 3
W_CS = W_POSE + 3
W_CUR = W_CS + N_CAMERA_STATE
W_FA = W_CUR + N_CURRENT_STATE
W_ACC = W_FA + 4
W_XS = W_ACC + N_ACC
N_WORK = W_XS + 6


@njit(cache=True, error_model="numpy", _nrt=False)
def _loop(work, p, q, dp, cam, ap, ref, cp, sp, seed, rec, met):
    # Compiled without the runtime's reference counting: every call below
    # would otherwise increment and decrement each array argument
    # atomically, a third of the loop's time, and a point of contention
    # between threads sharing an array.
    h = sp[SP_H]
    n_sub = int(sp[SP_SUBSTEPS])
    n_steps = int(sp[SP_N_STEPS])
    ss_start = int(sp[SP_SS_START])
    rec_every = int(sp[SP_REC_EVERY])
    key_d, key_cam, key_c = stream_keys(seed)
    x = work[W_X:W_X + 6]
    st = work[W_ST:W_ST + N_CTRL_STATE]
    out = work[W_OUT:W_OUT + N_CTRL_OUT]
    tau_d = work[W_TAU_D:W_TAU_D + 3]
    pose = work[W_POSE:W_POSE + 3]
    cs = work[W_CS:W_CS + N_CAMERA_STATE]
    cur = work[W_CUR:W_CUR + N_CURRENT_STATE]
    fa = work[W_FA:W_FA + 4]
    acc = work[W_ACC:W_ACC + N_ACC]
    xs = work[W_XS:W_XS + 6]
    metrics_reset(acc)
    met[M_DIVERGED_T] = np.nan
    ok = True
    k_done = 0
    for k in range(n_steps):
        t = k * h
        camera_measure(cam, cs, x, k, key_cam, pose)
        if k == 0:
            controller_reset(st, cp, pose[0], pose[1], pose[2], ref, k)
        controller_step(st, cp, q, pose[0], pose[1], pose[2], ref, k, out)
        ed, eth = metrics_update(acc, x, ref, k, out, t, h, ss_start, sp[SP_SETTLE_TOL],
                                 q[F_STATIC])
        if rec_every > 0 and k % rec_every == 0:
            # The period's disturbance and current are recorded with it.
            controller_diag(st, cp, out)
            for i in range(6):
                xs[i] = x[i]
            vcx, vcy = advance_period(x, out, p, q, dp, ap, cur, fa, key_d, key_c, k, t, h,
                                      n_sub, tau_d)
            record_row(rec, k // rec_every, t, xs, ref, k, out, tau_d, ed, eth, fa, vcx, vcy,
                       pose)
        else:
            advance_period(x, out, p, q, dp, ap, cur, fa, key_d, key_c, k, t, h, n_sub, tau_d)
        k_done = k + 1
        if diverged(x, sp[SP_DIV_POS], sp[SP_DIV_VEL]):
            ok = False
            met[M_DIVERGED_T] = k_done * h
            break
    metrics_finalize(acc, met, k_done, ss_start, h)
    return ok
