"""Dispatch to the compiled controllers by their type code, the ``type`` field.

Every compiled controller has ``*_reset(st, cp, x, y, psi, ref, k)`` and
``*_step(st, cp, q, x, y, psi, ref, k, out)`` (row ``k`` of the reference
table ``ref``: indexing, not a row view, keeps threads off the table's
reference count) with the outputs of ``bsrtrack.kernels.outputs``
(``O_*``).  Each type has its own parameter and state tables
(``ADRC_PARAMS``, ``PID_PARAMS``, ``SMC_PARAMS``, ``NMPC_PARAMS``;
``*_STATE``); every
parameter table starts with ``type``, and the vectors are sized for the
largest.
"""

import numpy as np
from numba import njit

from .layout import require
from .nmpc import (
    N_NMPC_PARAMS,
    N_NMPC_STATE,
    NMPC_PARAMS,
    NP_N,
    NS_FAILED,
    nmpc_reset,
    nmpc_scratch_size,
    nmpc_step,
)
from .outputs import N_DIAG, O_DIAG
from .pid import N_PID_PARAMS, N_PID_STATE, PID_PARAMS, pid_reset, pid_step
from .smc import N_SMC_PARAMS, N_SMC_STATE, SMC_PARAMS, smc_reset, smc_step
from .tracking import (
    ADRC_PARAMS,
    N_ADRC_PARAMS,
    N_ADRC_STATE,
    SX,
    SY,
    SYAW,
    V2,
    Z2,
    adrc_diag,
    adrc_reset,
    adrc_step,
)

TYPE_ADRC, TYPE_PID, TYPE_SMC, TYPE_NMPC = 0, 1, 2, 3
#: Parameter table of each type code.
PARAMS = {TYPE_ADRC: ADRC_PARAMS, TYPE_PID: PID_PARAMS, TYPE_SMC: SMC_PARAMS,
          TYPE_NMPC: NMPC_PARAMS}
N_CTRL_PARAMS = 96
# The NMPC's state (plan, EKF covariance) and work space are larger: they go
# after these slots (`controller_scratch`), so the others' vectors stay small.
N_CTRL_STATE = 48
CP_TYPE = 0
for _layout in PARAMS.values():
    require(_layout["type"] == CP_TYPE, f"{_layout.name}: 'type' must be the first field")
require(max(N_ADRC_PARAMS, N_PID_PARAMS, N_SMC_PARAMS, N_NMPC_PARAMS) <= N_CTRL_PARAMS,
        f"controller parameters need {max(N_ADRC_PARAMS, N_PID_PARAMS, N_SMC_PARAMS, N_NMPC_PARAMS)} slots, "
        f"N_CTRL_PARAMS is {N_CTRL_PARAMS}")
require(max(N_ADRC_STATE, N_PID_STATE, N_SMC_STATE) <= N_CTRL_STATE,
        f"controller state needs {max(N_ADRC_STATE, N_PID_STATE, N_SMC_STATE)} slots, "
        f"N_CTRL_STATE is {N_CTRL_STATE}")


@njit(cache=True, error_model="numpy")
def controller_scratch(cp):
    """Slots a controller needs after its ``N_CTRL_STATE`` of state (the NMPC's
    work space: the loop is compiled without memory management, so kernels
    allocate nothing); 0 for the others."""
    if cp[CP_TYPE] == TYPE_NMPC:
        return N_NMPC_STATE - N_CTRL_STATE + nmpc_scratch_size(int(cp[NP_N]))
    return 0


def state_size(cp):
    """Length of the state vector controller ``cp`` needs (state plus scratch)."""
    return N_CTRL_STATE + max(int(controller_scratch(cp)), 0)


@njit(cache=True, error_model="numpy")
def controller_reset(st, cp, x, y, psi, ref, k):
    """Initialise the controller of type ``cp[CP_TYPE]`` from the first pose and ``ref[k]``.

    Returns False for an unknown type code (nothing is run).
    """
    kind = cp[CP_TYPE]
    if kind == TYPE_ADRC:
        adrc_reset(st, cp, x, y, psi, ref, k)
    elif kind == TYPE_PID:
        pid_reset(st, cp, x, y, psi, ref, k)
    elif kind == TYPE_SMC:
        smc_reset(st, cp, x, y, psi, ref, k)
    elif kind == TYPE_NMPC:
        nmpc_reset(st, cp, x, y, psi, ref, k)
    else:
        return False
    return True


@njit(cache=True, error_model="numpy", inline="always")
def controller_step(st, cp, q, x, y, psi, ref, k, out):
    """One control period of the controller of type ``cp[CP_TYPE]``.

    Returns False for an unknown type code (``out`` is left as it was).
    """
    kind = cp[CP_TYPE]
    if kind == TYPE_ADRC:
        adrc_step(st, cp, q, x, y, psi, ref, k, out)
    elif kind == TYPE_PID:
        pid_step(st, cp, q, x, y, psi, ref, k, out)
    elif kind == TYPE_SMC:
        smc_step(st, cp, q, x, y, psi, ref, k, out)
    elif kind == TYPE_NMPC:
        nmpc_step(st, cp, q, x, y, psi, ref, k, out)
    else:
        return False
    return True


@njit(cache=True, error_model="numpy")
def controller_seed_rates(st, cp, vx, vy, r):
    """Start a controller's rate estimates at the robot's velocity (recovery from a failsafe).

    ADRC (and ADRC+): the X/Y ESOs' second states ``z2`` and TDs' ``v2`` take
    the world-frame velocity ``(vx, vy)`` [m/s], the yaw ESO's ``z2`` the yaw
    rate ``r`` [rad/s].  Returns False for the other types (nothing changed).
    """
    if cp[CP_TYPE] != TYPE_ADRC:
        return False
    st[SX + Z2] = vx
    st[SY + Z2] = vy
    st[SYAW + Z2] = r
    st[SX + V2] = vx
    st[SY + V2] = vy
    return True


@njit(cache=True, error_model="numpy")
def controller_diag(st, cp, out):
    """Controller internals into ``out[O_DIAG:]`` for a trace row (ADRC: TD and
    ESO states; NaN for controllers that have none)."""
    if cp[CP_TYPE] == TYPE_ADRC:
        adrc_diag(st, out)
    else:
        for j in range(N_DIAG):
            out[O_DIAG + j] = np.nan


@njit(cache=True, error_model="numpy")
def controller_failures(st, cp):
    """Failed solves of a controller that solves (NMPC: its count); NaN for the others."""
    if cp[CP_TYPE] == TYPE_NMPC:
        return st[NS_FAILED]
    return np.nan
