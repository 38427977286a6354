"""The closed loop: controller at its own rate, ZOH, RK4 plant, metrics.

One function, ``run_closed_loop``, serves a single simulation (with a
trace) and every run of a batch (metrics only, or a decimated trace).

Simulation vector ``sp`` (``SP_*``) and disturbance vector ``dp`` (``DP_*``)
are built by ``bsrtrack.simulation``.  Metrics are accumulated on the fly
into ``met`` (``M_*``), so a batch needs no trace memory.
"""

import math

import numpy as np
from numba import njit

from .common import stream_key, uniform01, wrap_angle
from .model import rk4_step
from .thrust import F_STATIC
from .tracking import (
    N_CTRL_OUT, N_CTRL_STATE, O_F1, O_PSI_D, O_SCALE, O_TAU_R, O_TAU_R_DEM,
    O_TAU_U, O_TAU_U_DEM, S_PSI_UNWRAP, SX, V1, V2, Z1, Z2, Z3,
    adrc_reset, adrc_step,
)
from .trajectory import reference_at

SP_H, SP_SUBSTEPS, SP_N_STEPS, SP_SS_START, SP_REC_EVERY = range(5)
SP_SETTLE_TOL, SP_DIV_POS, SP_DIV_VEL = 5, 6, 7
N_SIM = 8

DP_AMP_U, DP_AMP_V, DP_AMP_R, DP_HOLD = range(4)
N_DIST = 4

# Metrics: steady-state window (final part of the run) and whole run.
(M_ED_SS, M_ETH_SS_MEAN, M_ETH_SS_MAX, M_SURGE_SS, M_VREF_SS, M_ED_SS_MAX,
 M_SAT_FRAC, M_ED_RMSE, M_IAE, M_ITAE, M_ETH_MAX, M_EFFORT, M_SMOOTHNESS,
 M_SETTLE, M_ED_FINAL, M_STEPS_DONE, M_DIVERGED_T) = range(17)
N_MET = 17
METRIC_NAMES = (
    "ed_ss", "etheta_ss_mean", "etheta_ss_max", "surge_ss", "v_ref", "ed_ss_max",
    "saturated_fraction", "ed_rmse", "iae", "itae", "etheta_max", "effort",
    "smoothness", "settling_time", "ed_final", "steps_done", "diverged_t",
)

# Trace columns, one row per recorded control step.
TRACE_NAMES = (
    "t", "x", "y", "psi", "u", "v", "r",
    "xr", "yr", "psi_r", "vxr", "vyr", "psi_d",
    "td_x1", "td_x2", "td_y1", "td_y2", "td_psi1", "td_psi2",
    "eso_x1", "eso_x2", "eso_x3", "eso_y1", "eso_y2", "eso_y3",
    "eso_psi1", "eso_psi2", "eso_psi3", "psi_unwrapped",
    "tau_u_dem", "tau_r_dem", "tau_u", "tau_r",
    "f1", "f2", "f3", "f4", "scale", "tau_du", "tau_dv", "tau_dr",
    "e_d", "e_theta",
)
N_TRACE = len(TRACE_NAMES)


@njit(cache=True)
def _record(rec, i, t, x, xr, yr, psi_r, vxr, vyr, st, out, tau_d, ed, eth):
    """Write trace row ``i`` (columns of TRACE_NAMES), element by element."""
    rec[i, 0] = t
    for j in range(6):
        rec[i, 1 + j] = x[j]
    rec[i, 7], rec[i, 8], rec[i, 9], rec[i, 10], rec[i, 11] = xr, yr, psi_r, vxr, vyr
    rec[i, 12] = out[O_PSI_D]
    for c in range(3):
        s = SX + 5 * c  # channel blocks are contiguous: SX, SY, SYAW
        rec[i, 13 + 2 * c] = st[s + V1]
        rec[i, 14 + 2 * c] = st[s + V2]
        rec[i, 19 + 3 * c] = st[s + Z1]
        rec[i, 20 + 3 * c] = st[s + Z2]
        rec[i, 21 + 3 * c] = st[s + Z3]
    rec[i, 28] = st[S_PSI_UNWRAP]
    rec[i, 29], rec[i, 30] = out[O_TAU_U_DEM], out[O_TAU_R_DEM]
    rec[i, 31], rec[i, 32] = out[O_TAU_U], out[O_TAU_R]
    for j in range(4):
        rec[i, 33 + j] = out[O_F1 + j]
    rec[i, 37] = out[O_SCALE]
    for j in range(3):
        rec[i, 38 + j] = tau_d[j]
    rec[i, 41], rec[i, 42] = ed, eth


@njit(cache=True)
def run_closed_loop(x0, p, q, dp, tp, cp, sp, seed, rec, met):
    """Simulate one closed-loop run.

    Parameters
    ----------
    x0 : ndarray, shape (6,)
        Initial plant state ``[x, y, psi, u, v, r]``.
    p, q, dp, tp, cp, sp : ndarray
        Plant, allocator, disturbance, trajectory, controller and simulation
        vectors (see the kernel modules).
    seed : int
        Disturbance stream seed.
    rec : ndarray, shape (n_rec, N_TRACE)
        Trace rows, one every ``sp[SP_REC_EVERY]`` control steps (0: none).
    met : ndarray, shape (N_MET,)
        Receives the metrics.

    Returns
    -------
    bool
        False when the run diverged (non-finite or absurd state); the
        metrics then cover the steps done and ``M_DIVERGED_T`` says when.
    """
    h = sp[SP_H]
    n_sub = int(sp[SP_SUBSTEPS])
    n_steps = int(sp[SP_N_STEPS])
    ss_start = int(sp[SP_SS_START])
    rec_every = int(sp[SP_REC_EVERY])
    settle_tol = sp[SP_SETTLE_TOL]
    div_pos, div_vel = sp[SP_DIV_POS], sp[SP_DIV_VEL]
    hold = max(int(dp[DP_HOLD]), 1)
    dt = h / n_sub
    fs = q[F_STATIC]
    key = stream_key(seed)

    x = x0.copy()
    st = np.zeros(N_CTRL_STATE)
    out = np.zeros(N_CTRL_OUT)
    tau = np.zeros(3)
    tau_d = np.zeros(3)
    f_prev = np.zeros(4)

    sum_ed_ss = sum_eth_ss = sum_u_ss = sum_vref_ss = 0.0
    max_ed_ss = max_eth_ss = max_eth = 0.0
    sum_ed2 = iae = itae = effort = tv = 0.0
    n_sat = 0
    last_above = -1.0
    ed = 0.0
    ok = True
    met[M_DIVERGED_T] = np.nan
    k_done = 0
    for k in range(n_steps):
        t = k * h
        xr, yr, vxr, vyr = reference_at(tp, t)
        psi_meas = wrap_angle(x[2])  # ideal camera
        if k == 0:
            adrc_reset(st, cp, x[0], x[1], psi_meas, xr, yr, vxr, vyr)
        adrc_step(st, cp, q, x[0], x[1], psi_meas, xr, yr, vxr, vyr, out)

        j = k // hold  # disturbances redrawn every `hold` control steps
        tau_d[0] = dp[DP_AMP_U] * (uniform01(key, 3 * j) - 0.5)
        tau_d[1] = dp[DP_AMP_V] * (uniform01(key, 3 * j + 1) - 0.5)
        tau_d[2] = dp[DP_AMP_R] * (uniform01(key, 3 * j + 2) - 0.5)
        tau[0] = out[O_TAU_U] + tau_d[0]
        tau[1] = tau_d[1]
        tau[2] = out[O_TAU_R] + tau_d[2]

        ex, ey = xr - x[0], yr - x[1]
        ed = math.sqrt(ex * ex + ey * ey)
        psi_r = math.atan2(vyr, vxr)
        eth = wrap_angle(psi_r - x[2])
        aeth = abs(eth)
        sum_ed2 += ed * ed
        iae += ed * h
        itae += t * ed * h
        max_eth = max(max_eth, aeth)
        if ed > settle_tol:
            last_above = t
        if out[O_SCALE] < 1.0:
            n_sat += 1
        for i in range(4):
            f = out[O_F1 + i]
            effort += abs(f - fs) * h
            if k > 0:
                tv += abs(f - f_prev[i])
            f_prev[i] = f
        if k >= ss_start:
            sum_ed_ss += ed
            sum_eth_ss += aeth
            sum_u_ss += x[3]
            sum_vref_ss += math.sqrt(vxr * vxr + vyr * vyr)
            max_ed_ss = max(max_ed_ss, ed)
            max_eth_ss = max(max_eth_ss, aeth)
        if rec_every > 0 and k % rec_every == 0:
            _record(rec, k // rec_every, t, x, xr, yr, psi_r, vxr, vyr, st, out,
                    tau_d, ed, eth)

        for _ in range(n_sub):
            rk4_step(x, tau, p, dt)
        k_done = k + 1
        if not (abs(x[0]) < div_pos and abs(x[1]) < div_pos
                and abs(x[3]) < div_vel and abs(x[4]) < div_vel
                and abs(x[5]) < div_vel and math.isfinite(x[2])):
            ok = False
            met[M_DIVERGED_T] = k_done * h
            break

    n_ss = max(k_done - ss_start, 0)
    if n_ss > 0:
        met[M_ED_SS] = sum_ed_ss / n_ss
        met[M_ETH_SS_MEAN] = sum_eth_ss / n_ss
        met[M_ETH_SS_MAX] = max_eth_ss
        met[M_SURGE_SS] = sum_u_ss / n_ss
        met[M_VREF_SS] = sum_vref_ss / n_ss
        met[M_ED_SS_MAX] = max_ed_ss
    else:
        for i in (M_ED_SS, M_ETH_SS_MEAN, M_ETH_SS_MAX, M_SURGE_SS, M_VREF_SS,
                  M_ED_SS_MAX):
            met[i] = np.nan
    duration = max(k_done, 1) * h
    met[M_SAT_FRAC] = n_sat / max(k_done, 1)
    met[M_ED_RMSE] = math.sqrt(sum_ed2 / max(k_done, 1))
    met[M_IAE] = iae
    met[M_ITAE] = itae
    met[M_ETH_MAX] = max_eth
    met[M_EFFORT] = effort
    met[M_SMOOTHNESS] = tv / duration
    met[M_SETTLE] = last_above + h if last_above >= 0.0 else 0.0
    met[M_ED_FINAL] = ed
    met[M_STEPS_DONE] = k_done
    return ok
