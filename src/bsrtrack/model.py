"""The BSR plant: parameters (Table I) and dynamics (eq. 1-4)."""

from dataclasses import asdict, dataclass

import numpy as np

from ._validate import positive, scalar, vector
from .errors import InputError
from .kernels.model import PLANT, bsr_rhs, rk4_step

__all__ = ["BSRParams", "rhs", "rk4"]


@dataclass(frozen=True)
class BSRParams:
    """Rigid-body plus added-mass inertia and linear damping (Table I).

    Attributes
    ----------
    m11, m22 : float
        Surge and sway inertia [kg].
    m33 : float
        Yaw inertia [kg m^2].
    d11, d22 : float
        Surge and sway linear damping [kg/s].
    d33 : float
        Yaw linear damping [kg m^2/s].
    """

    m11: float = 4.0
    m22: float = 4.0
    m33: float = 4.0
    d11: float = 0.14
    d22: float = 8.0
    d33: float = 0.24

    def __post_init__(self):
        positive(self, "m11", "m22", "m33", "d11", "d22", "d33")

    def as_array(self):
        """Kernel vector (``bsrtrack.kernels.model.PLANT``), packed by name."""
        return PLANT.pack(asdict(self))


def rhs(x, tau, params=BSRParams(), current=(0.0, 0.0)):
    """State derivative of the BSR, eq. (3)-(4).

    Parameters
    ----------
    x : array_like, shape (6,)
        ``[x, y, psi, u, v, r]`` [m, m, rad, m/s, m/s, rad/s].
    tau : array_like, shape (3,)
        ``[tau_u, tau_v, tau_r]`` [N, N, N m]: control plus disturbance.
        The H configuration cannot push sideways, so ``tau_v`` is
        disturbance only.
    params : BSRParams
    current : tuple
        Ocean current ``(vcx, vcy)`` [m/s] in the world frame; ``u, v`` are
        then relative to the water.

    Returns
    -------
    ndarray, shape (6,)

    Raises
    ------
    InputError
        (a ValueError) when an argument has the wrong shape or is not finite.
    """
    xa, ta, p, cur = _arguments(x, tau, params, current)
    out = np.empty(6)
    bsr_rhs(xa, ta, p, out, cur[0], cur[1])
    return out


def rk4(x, tau, dt, params=BSRParams(), current=(0.0, 0.0)):
    """One classical RK4 step of ``dt`` [s] with ``tau`` held; returns the new state.

    Arguments as in `rhs`; ``dt`` must be finite (negative steps integrate
    backward).
    """
    xa, ta, p, cur = _arguments(x, tau, params, current)
    step = scalar(dt, "dt")
    rk4_step(xa, ta[0], ta[1], ta[2], p, step, cur[0], cur[1])
    return xa


def _arguments(x, tau, params, current):
    # The kernels index without bounds checks: shapes are checked first.
    if not isinstance(params, BSRParams):
        raise InputError(f"params must be a BSRParams, got {type(params).__name__}")
    return (vector(x, 6, "x", "[x, y, psi, u, v, r]"),
            vector(tau, 3, "tau", "[tau_u, tau_v, tau_r]"), params.as_array(),
            vector(current, 2, "current", "[vcx, vcy]"))
