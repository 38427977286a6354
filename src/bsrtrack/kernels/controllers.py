"""Dispatch to the compiled controllers by ``cp[0]``, their type code.

Every compiled controller has ``*_reset(st, cp, x, y, psi, ref, k)`` and
``*_step(st, cp, q, x, y, psi, ref, k, out)`` (row ``k`` of the reference
table ``ref``: indexing, not a row view, keeps threads off the table's
reference count) with the outputs of
``bsrtrack.kernels.tracking`` (``O_*``).  Parameter and state vectors are
sized for the largest of them.
"""

import numpy as np
from numba import njit

from .pid import N_PID_PARAMS, N_PID_STATE, pid_reset, pid_step
from .smc import N_SMC_PARAMS, N_SMC_STATE, smc_reset, smc_step
from .tracking import (  # noqa: F401
    N_ADRC_PARAMS,
    N_ADRC_STATE,
    N_CTRL_OUT,
    N_DIAG,
    O_DIAG,
    adrc_diag,
    adrc_reset,
    adrc_step,
)

TYPE_ADRC, TYPE_PID, TYPE_SMC = 0, 1, 2
N_CTRL_PARAMS = 64
N_CTRL_STATE = 32
assert max(N_ADRC_PARAMS, N_PID_PARAMS, N_SMC_PARAMS) <= N_CTRL_PARAMS
assert max(N_ADRC_STATE, N_PID_STATE, N_SMC_STATE) <= N_CTRL_STATE


@njit(cache=True, error_model="numpy")
def controller_reset(st, cp, x, y, psi, ref, k):
    """Initialise the controller of type ``cp[0]`` from the first pose and ``ref[k]``."""
    kind = int(cp[0])
    if kind == TYPE_PID:
        pid_reset(st, cp, x, y, psi, ref, k)
    elif kind == TYPE_SMC:
        smc_reset(st, cp, x, y, psi, ref, k)
    else:
        adrc_reset(st, cp, x, y, psi, ref, k)


@njit(cache=True, error_model="numpy", inline="always")
def controller_step(st, cp, q, x, y, psi, ref, k, out):
    """One control period of the controller of type ``cp[0]``."""
    kind = int(cp[0])
    if kind == TYPE_PID:
        pid_step(st, cp, q, x, y, psi, ref, k, out)
    elif kind == TYPE_SMC:
        smc_step(st, cp, q, x, y, psi, ref, k, out)
    else:
        adrc_step(st, cp, q, x, y, psi, ref, k, out)


@njit(cache=True, error_model="numpy")
def controller_diag(st, cp, out):
    """Controller internals into ``out[O_DIAG:]`` for a trace row (ADRC: TD and
    ESO states; NaN for controllers that have none)."""
    if int(cp[0]) == TYPE_ADRC:
        adrc_diag(st, out)
    else:
        for j in range(N_DIAG):
            out[O_DIAG + j] = np.nan
