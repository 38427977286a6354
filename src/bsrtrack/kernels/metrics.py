"""Tracking metrics accumulated on the fly, one control period at a time.

``metrics_update`` adds period ``k`` to an accumulator ``acc`` (``A_*``) and
``metrics_finalize`` turns it into the metric vector ``met`` (``METRICS``:
``M_*``, named by ``METRIC_NAMES``), so a batch of runs needs no trace memory.  Errors use
the true state: ``e_d`` is the distance to the reference point and
``e_theta = wrap(psi_r - psi)`` with ``psi_r`` the path heading.  ``*_ss``
are over the periods from ``ss_start`` (the final window).

Whole-run metrics (the options are set by ``metrics_configure`` after
``metrics_reset``; without it, the defaults of ``SimulationConfig``):

- ``settle_time`` [s]: the first control instant ``t_s`` after which e_d
  stays at most ``settle_band`` at every instant of ``[t_s, t_s +
  settle_hold]``; NaN if that never happens (also when the run ends within
  ``settle_hold`` of the last entry into the band).
- ``ed_max_settled``, ``ed_p95_settled`` [m]: the largest and the 95th
  percentile of e_d from ``t_s`` to the end (NaN when not settled).  The
  percentile comes, so that a batch needs no trace, from a histogram of
  ``N_BINS`` bins (``SUB`` per octave, each at most 12.5% wide) from
  ``HIST_LO`` (1 um) to ``HIST_HI`` (16 m), interpolated linearly within its
  bin and capped at the exact maximum: within one bin of the exact
  percentile.
- ``iae`` [m s]: the integral of e_d over the whole run.
- ``off_path_fraction``: the fraction of control periods with e_d above
  ``lost_distance``.
"""

import math

import numpy as np
from numba import njit

from .common import wrap_angle
from .layout import Layout
from .outputs import O_F1, O_SCALE
from .reference import PSIR, VXR, VYR, XR, YR

#: The e_d histogram of the settled part of a run: ``SUB`` bins per octave (each
#: at most 1 / SUB = 12.5% wide, equal widths within an octave) from
#: ``HIST_LO = 2^E_LO`` to ``HIST_HI`` [m]; the bin comes from the float's exponent
#: and mantissa (``frexp``), which costs a fraction of a logarithm.
SUB, E_LO, OCTAVES = 8, -20, 24
N_BINS = SUB * OCTAVES
HIST_LO, HIST_HI = 2.0 ** E_LO, 2.0 ** (E_LO + OCTAVES)
#: Defaults of the whole-run options (those of ``SimulationConfig``) [m, s, m].
SETTLE_BAND, SETTLE_HOLD, LOST_DISTANCE = 0.05, 10.0, 0.15

ACCUMULATOR = Layout("metric accumulator", [
    "sum_ed_ss", "sum_eth_ss", "sum_u_ss", "sum_vref_ss", "max_ed_ss", "max_eth_ss",
    "max_eth", "sum_ed2", "iae", "itae", "effort", "tv", "nsat", "last_above", "ed",
    ("fprev", 4),  # last period's forces
    "band", "hold", "lost",  # whole-run options (metrics_configure)
    "run_start",  # when e_d last entered the band, not yet settled (-1: outside it)
    "run_max",  # largest e_d since then
    "settled_t", "max_settled", "n_settled", "n_off",
    ("hist", N_BINS),  # e_d since run_start (then since settling)
])
(A_SUM_ED_SS, A_SUM_ETH_SS, A_SUM_U_SS, A_SUM_VREF_SS, A_MAX_ED_SS, A_MAX_ETH_SS, A_MAX_ETH,
 A_SUM_ED2, A_IAE, A_ITAE, A_EFFORT, A_TV, A_NSAT, A_LAST_ABOVE, A_ED, A_FPREV) = ACCUMULATOR.at(
    "sum_ed_ss sum_eth_ss sum_u_ss sum_vref_ss max_ed_ss max_eth_ss max_eth sum_ed2 iae itae "
    "effort tv nsat last_above ed fprev")
(A_BAND, A_HOLD, A_LOST, A_RUN_START, A_RUN_MAX, A_SETTLED_T, A_MAX_SETTLED, A_N_SETTLED,
 A_N_OFF, A_HIST) = ACCUMULATOR.at(
    "band hold lost run_start run_max settled_t max_settled n_settled n_off hist")
N_ACC = ACCUMULATOR.size

METRICS = Layout("metrics", [
    "ed_ss", "etheta_ss_mean", "etheta_ss_max", "surge_ss", "v_ref", "ed_ss_max",
    "saturated_fraction", "ed_rmse", "iae", "itae", "etheta_max", "effort",
    "smoothness", "settling_time", "ed_final", "steps_done", "diverged_t",
    "nmpc_failed_solves",  # solves not applied (NMPC; NaN for controllers that do not solve)
    "settle_time", "ed_max_settled", "ed_p95_settled", "off_path_fraction",
])
M_SETTLE_TIME, M_ED_MAX_SETTLED, M_ED_P95_SETTLED, M_OFF_PATH = METRICS.at(
    "settle_time ed_max_settled ed_p95_settled off_path_fraction")
(M_ED_SS, M_ETH_SS_MEAN, M_ETH_SS_MAX, M_SURGE_SS, M_VREF_SS, M_ED_SS_MAX,
 M_SAT_FRAC, M_ED_RMSE, M_IAE, M_ITAE, M_ETH_MAX, M_EFFORT, M_SMOOTHNESS,
 M_SETTLE, M_ED_FINAL, M_STEPS_DONE, M_DIVERGED_T) = METRICS.at(
    "ed_ss etheta_ss_mean etheta_ss_max surge_ss v_ref ed_ss_max saturated_fraction ed_rmse "
    "iae itae etheta_max effort smoothness settling_time ed_final steps_done diverged_t")
M_NMPC_FAILED = METRICS["nmpc_failed_solves"]
N_MET = METRICS.size
METRIC_NAMES = METRICS.names


@njit(cache=True, error_model="numpy")
def metrics_reset(acc):
    """Empty accumulator."""
    for i in range(N_ACC):
        acc[i] = 0.0
    acc[A_LAST_ABOVE] = -1.0
    acc[A_RUN_START] = -1.0
    acc[A_SETTLED_T] = -1.0
    metrics_configure(acc, SETTLE_BAND, SETTLE_HOLD, LOST_DISTANCE)


@njit(cache=True, error_model="numpy")
def metrics_configure(acc, band, hold, lost):
    """Set the whole-run options: settle band [m] and hold [s], lost distance [m]."""
    acc[A_BAND] = band
    acc[A_HOLD] = hold
    acc[A_LOST] = lost


@njit(cache=True, error_model="numpy", inline="always")
def _hist_add(acc, ed):
    if ed <= HIST_LO:
        b = 0
    else:
        m, e = math.frexp(ed)  # ed = m 2^e, m in [0.5, 1)
        b = min((e - 1 - E_LO) * SUB + int((2.0 * m - 1.0) * SUB), N_BINS - 1)
    acc[A_HIST + b] += 1.0
    acc[A_N_SETTLED] += 1.0


@njit(cache=True, error_model="numpy")
def bin_edge(b):
    """Lower edge of histogram bin ``b`` (a float bin number: interpolates within) [m]."""
    octave = math.floor(b / SUB)
    return 2.0 ** (E_LO + octave) * (1.0 + (b - octave * SUB) / SUB)


@njit(cache=True, error_model="numpy")
def _whole_run(acc, ed, t, h):
    """The settle-time state machine, the settled histogram and time off the path.

    Called, not inlined: inlined into the closed loop it cost 12% of the
    loop's speed (the loop's code grew), called 3% (bench: paper-circle,
    metrics only, CPU time, interleaved with the previous revision).
    """
    if ed > acc[A_LOST]:
        acc[A_N_OFF] += 1.0
    if acc[A_SETTLED_T] >= 0.0:
        acc[A_MAX_SETTLED] = max(acc[A_MAX_SETTLED], ed)
        _hist_add(acc, ed)
    elif ed <= acc[A_BAND]:
        if acc[A_RUN_START] < 0.0:  # entered the band: a new candidate
            acc[A_RUN_START] = t
            acc[A_RUN_MAX] = ed
            for i in range(N_BINS):
                acc[A_HIST + i] = 0.0
            acc[A_N_SETTLED] = 0.0
        else:
            acc[A_RUN_MAX] = max(acc[A_RUN_MAX], ed)
        _hist_add(acc, ed)
        if t - acc[A_RUN_START] >= acc[A_HOLD] - 0.25 * h:  # held for the whole hold
            acc[A_SETTLED_T] = acc[A_RUN_START]
            acc[A_MAX_SETTLED] = acc[A_RUN_MAX]
    else:
        acc[A_RUN_START] = -1.0


@njit(cache=True, error_model="numpy")
def hist_quantile(acc, q):
    """Quantile ``q`` of the settled histogram [m] (linear within the bin, at
    most the settled maximum); NaN when empty."""
    n = acc[A_N_SETTLED]
    if n <= 0.0:
        return np.nan
    target = q * n
    cum = 0.0
    for b in range(N_BINS):
        c = acc[A_HIST + b]
        if c > 0.0 and cum + c >= target:
            f = (target - cum) / c
            return min(bin_edge(b + f), acc[A_MAX_SETTLED])
        cum += c
    return acc[A_MAX_SETTLED]


@njit(cache=True, error_model="numpy", inline="always")
def metrics_update(acc, x, ref, k, out, t, h, ss_start, settle_tol, fs):
    """Add control period ``k`` (state ``x`` at ``t``, reference row ``ref[k]``,
    controller outputs ``out``); returns ``(e_d, e_theta)``."""
    ex, ey = ref[k, XR] - x[0], ref[k, YR] - x[1]
    ed = math.sqrt(ex * ex + ey * ey)
    eth = wrap_angle(ref[k, PSIR] - x[2])
    aeth = abs(eth)
    acc[A_SUM_ED2] += ed * ed
    acc[A_IAE] += ed * h
    acc[A_ITAE] += t * ed * h
    acc[A_MAX_ETH] = max(acc[A_MAX_ETH], aeth)
    if ed > settle_tol:
        acc[A_LAST_ABOVE] = t
    if out[O_SCALE] < 1.0:
        acc[A_NSAT] += 1.0
    for i in range(4):
        f = out[O_F1 + i]
        acc[A_EFFORT] += abs(f - fs) * h
        if k > 0:
            acc[A_TV] += abs(f - acc[A_FPREV + i])
        acc[A_FPREV + i] = f
    if k >= ss_start:
        acc[A_SUM_ED_SS] += ed
        acc[A_SUM_ETH_SS] += aeth
        acc[A_SUM_U_SS] += x[3]
        vx, vy = ref[k, VXR], ref[k, VYR]
        acc[A_SUM_VREF_SS] += math.sqrt(vx * vx + vy * vy)
        acc[A_MAX_ED_SS] = max(acc[A_MAX_ED_SS], ed)
        acc[A_MAX_ETH_SS] = max(acc[A_MAX_ETH_SS], aeth)
    _whole_run(acc, ed, t, h)
    acc[A_ED] = ed
    return ed, eth


@njit(cache=True, error_model="numpy")
def metrics_finalize(acc, met, k_done, ss_start, h):
    """Metric vector from the accumulator after ``k_done`` periods.

    ``M_DIVERGED_T`` is left as it is (the loop sets it).
    """
    n_ss = max(k_done - ss_start, 0)
    if n_ss > 0:
        met[M_ED_SS] = acc[A_SUM_ED_SS] / n_ss
        met[M_ETH_SS_MEAN] = acc[A_SUM_ETH_SS] / n_ss
        met[M_ETH_SS_MAX] = acc[A_MAX_ETH_SS]
        met[M_SURGE_SS] = acc[A_SUM_U_SS] / n_ss
        met[M_VREF_SS] = acc[A_SUM_VREF_SS] / n_ss
        met[M_ED_SS_MAX] = acc[A_MAX_ED_SS]
    else:
        for i in (M_ED_SS, M_ETH_SS_MEAN, M_ETH_SS_MAX, M_SURGE_SS, M_VREF_SS, M_ED_SS_MAX):
            met[i] = np.nan
    n = max(k_done, 1)
    met[M_SAT_FRAC] = acc[A_NSAT] / n
    met[M_ED_RMSE] = math.sqrt(acc[A_SUM_ED2] / n)
    met[M_IAE] = acc[A_IAE]
    met[M_ITAE] = acc[A_ITAE]
    met[M_ETH_MAX] = acc[A_MAX_ETH]
    met[M_EFFORT] = acc[A_EFFORT]
    met[M_SMOOTHNESS] = acc[A_TV] / (n * h)
    met[M_SETTLE] = acc[A_LAST_ABOVE] + h if acc[A_LAST_ABOVE] >= 0.0 else 0.0
    met[M_ED_FINAL] = acc[A_ED]
    met[M_STEPS_DONE] = k_done
    met[M_NMPC_FAILED] = np.nan  # the loop fills it for a controller that solves
    settled = acc[A_SETTLED_T] >= 0.0
    met[M_SETTLE_TIME] = acc[A_SETTLED_T] if settled else np.nan
    met[M_ED_MAX_SETTLED] = acc[A_MAX_SETTLED] if settled else np.nan
    met[M_ED_P95_SETTLED] = hist_quantile(acc, 0.95) if settled else np.nan
    met[M_OFF_PATH] = acc[A_N_OFF] / n if k_done > 0 else np.nan
