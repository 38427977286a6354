"""Disturbances acting on the BSR: forces and ocean current (composable).

Disturbance vector ``dp`` (``DP_*``), built by ``bsrtrack.disturbances``:

- Table I uniform forces ``amp * (rand - 0.5)``, redrawn every ``hold``
  control periods;
- an ocean current: constant mean ``(cur_x, cur_y)`` plus a first-order
  Gauss-Markov fluctuation per axis (std ``gm_sigma``, correlation time
  ``gm_tau``), entering through the velocity relative to the water;
- sinusoidal wave forcing ``amp_i sin(omega t + phase)`` on surge, sway, yaw;
- up to ``MAX_EVENTS`` step or impulse forces.

Every term is evaluated at the control instants and held over the period.
"""

import math

from numba import njit

from .common import normal01, uniform01
from .layout import Layout

EVENT = Layout("disturbance event", "kind t0 duration tu tv tr")
EV_KIND, EV_T0, EV_DURATION, EV_TU, EV_TV, EV_TR = EVENT.at("kind t0 duration tu tv tr")
N_EVENT = EVENT.size
MAX_EVENTS = 8
EVENT_STEP, EVENT_IMPULSE = 0, 1
DISTURBANCE = Layout("disturbance", [
    "amp_u", "amp_v", "amp_r", "hold", "cur_x", "cur_y", "gm_sigma", "gm_tau",
    "wave_u", "wave_v", "wave_r", "wave_omega", "wave_phase", "n_events",
    ("events", N_EVENT * MAX_EVENTS),
])
DP_AMP_U, DP_AMP_V, DP_AMP_R, DP_HOLD = DISTURBANCE.at("amp_u amp_v amp_r hold")
DP_CUR_X, DP_CUR_Y, DP_GM_SIGMA, DP_GM_TAU = DISTURBANCE.at("cur_x cur_y gm_sigma gm_tau")
DP_WAVE_U, DP_WAVE_V, DP_WAVE_R, DP_WAVE_OMEGA, DP_WAVE_PHASE = DISTURBANCE.at(
    "wave_u wave_v wave_r wave_omega wave_phase")
DP_N_EVENTS, DP_EVENTS = DISTURBANCE.at("n_events events")
N_DIST = DISTURBANCE.size

# Current state: the Gauss-Markov fluctuation per axis.
N_CURRENT_STATE = 2


@njit(cache=True, error_model="numpy")
def disturbance_forces(dp, key, k, t, out):
    """Disturbance force ``[tau_du, tau_dv, tau_dr]`` [N, N, N m] over period ``k``."""
    hold = dp[DP_HOLD]
    # A hold beyond int64 (longer than any run) is one draw, not an overflow.
    j = k // max(int(hold), 1) if hold < 9.2e18 else 0
    out[0] = dp[DP_AMP_U] * (uniform01(key, 3 * j) - 0.5)
    out[1] = dp[DP_AMP_V] * (uniform01(key, 3 * j + 1) - 0.5)
    out[2] = dp[DP_AMP_R] * (uniform01(key, 3 * j + 2) - 0.5)
    if dp[DP_WAVE_OMEGA] != 0.0:
        s = math.sin(dp[DP_WAVE_OMEGA] * t + dp[DP_WAVE_PHASE])
        out[0] += dp[DP_WAVE_U] * s
        out[1] += dp[DP_WAVE_V] * s
        out[2] += dp[DP_WAVE_R] * s
    for e in range(int(dp[DP_N_EVENTS])):
        b = DP_EVENTS + N_EVENT * e
        t0 = dp[b + EV_T0]
        if t >= t0 and (dp[b + EV_KIND] == EVENT_STEP or t < t0 + dp[b + EV_DURATION]):
            out[0] += dp[b + EV_TU]
            out[1] += dp[b + EV_TV]
            out[2] += dp[b + EV_TR]


@njit(cache=True, error_model="numpy")
def current_update(dp, cs, key, k, h):
    """Ocean current ``(vcx, vcy)`` [m/s] over period ``k``; advances ``cs``.

    The fluctuation is exactly discretised: ``w' = a w + sigma sqrt(1 - a^2) n``
    with ``a = exp(-h / gm_tau)``, started from its stationary distribution,
    so its variance is ``gm_sigma^2`` and its correlation time ``gm_tau``.
    """
    sigma = dp[DP_GM_SIGMA]
    if sigma > 0.0:
        if k == 0:
            cs[0] = sigma * normal01(key, 0)
            cs[1] = sigma * normal01(key, 1)
        else:
            a = math.exp(-h / dp[DP_GM_TAU])
            g = sigma * math.sqrt(1.0 - a * a)
            cs[0] = a * cs[0] + g * normal01(key, 2 * k)
            cs[1] = a * cs[1] + g * normal01(key, 2 * k + 1)
    return dp[DP_CUR_X] + cs[0], dp[DP_CUR_Y] + cs[1]
