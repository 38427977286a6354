"""Propeller dynamics between the allocator's command and the thrust delivered.

Actuator vector ``ap`` (``AP_*``), built by ``bsrtrack.thrusters``.  Per
propeller and per plant substep, in this order: a failure overrides the
command (dead: 0 N; stuck: a fixed force) from its time on; a dead zone
delivers nothing for ``|f| < deadzone``; a first-order lag with time constant
``tau`` (exactly discretised) follows the command, and its change is bounded
by ``rate`` [N/s].  All zero: ideal propellers (the paper's).
"""

import math

from numba import njit

from .layout import Layout

PROPELLERS = Layout("propellers",
                    "tau rate deadzone fail_index fail_time fail_mode fail_value")
AP_TAU, AP_RATE, AP_DEADZONE, AP_FAIL_INDEX, AP_FAIL_TIME, AP_FAIL_MODE, AP_FAIL_VALUE = (
    PROPELLERS.at("tau rate deadzone fail_index fail_time fail_mode fail_value"))
N_ACT = PROPELLERS.size
FAIL_DEAD, FAIL_STUCK = 0, 1


@njit(cache=True, error_model="numpy")
def actuators_ideal(ap):
    """True when the propellers deliver their command at once (no dynamics, no failure)."""
    return (ap[AP_TAU] <= 0.0 and ap[AP_RATE] <= 0.0 and ap[AP_DEADZONE] <= 0.0
            and ap[AP_FAIL_INDEX] < 0)


@njit(cache=True, error_model="numpy")
def actuator_substep(f, cmd, ap, t, dt):
    """Advance the delivered forces ``f`` (4,) toward the command ``cmd`` (>= 4,) over ``dt``."""
    tau, rate, dz = ap[AP_TAU], ap[AP_RATE], ap[AP_DEADZONE]
    fail = int(ap[AP_FAIL_INDEX])
    ideal = tau <= 0.0 and rate <= 0.0
    alpha = 1.0 - math.exp(-dt / tau) if tau > 0.0 else 1.0
    for i in range(4):
        target = cmd[i]
        if i == fail and t >= ap[AP_FAIL_TIME]:
            f[i] = 0.0 if ap[AP_FAIL_MODE] == FAIL_DEAD else ap[AP_FAIL_VALUE]
            continue
        if abs(target) < dz:
            target = 0.0
        if ideal:
            f[i] = target
            continue
        step = alpha * (target - f[i])
        if rate > 0.0:
            step = min(max(step, -rate * dt), rate * dt)
        f[i] += step
