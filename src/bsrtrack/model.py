"""The BSR plant: parameters (Table I) and dynamics (eq. 1-4)."""

from dataclasses import asdict, dataclass

import numpy as np

from ._validate import positive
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
    """
    out = np.empty(6)
    bsr_rhs(np.asarray(x, dtype=np.float64), np.asarray(tau, dtype=np.float64),
            params.as_array(), out, float(current[0]), float(current[1]))
    return out


def rk4(x, tau, dt, params=BSRParams(), current=(0.0, 0.0)):
    """One classical RK4 step of ``dt`` [s] with ``tau`` held; returns the new state."""
    xn = np.array(x, dtype=np.float64)
    tu, tv, tr = (float(v) for v in tau)
    rk4_step(xn, tu, tv, tr, params.as_array(), float(dt), float(current[0]), float(current[1]))
    return xn
