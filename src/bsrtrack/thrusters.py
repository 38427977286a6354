"""Thrust allocation for four fixed propellers in H configuration (eq. 5-8)."""

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ._validate import choice, fail, finite, integer, nonnegative, positive, scalar, vector
from .errors import InputError
from .kernels.thrust import THRUSTERS, allocate_kernel, wrench_kernel

__all__ = ["ThrusterParams", "Propellers", "Allocation", "allocate", "allocate_report", "wrench"]


@dataclass(frozen=True)
class ThrusterParams:
    """Propeller geometry and force bounds.

    Attributes
    ----------
    a : float
        Yaw moment arm ``l sin(alpha)`` [m]; the paper gives 2a = 0.055 m.
    f_static : float
        Force every propeller gives at rest [N] (eq. 6).
    f_min, f_max : float
        Bounds on each propeller force [N] (eq. 7); need
        ``f_min < f_static < f_max``.
    """

    a: float = 0.0275
    f_static: float = 1.0
    f_min: float = 0.0
    f_max: float = 2.0

    def __post_init__(self):
        positive(self, "a")
        finite(self, "f_static", "f_min", "f_max")
        if not self.f_min < self.f_static < self.f_max:
            fail(self, "f_static", "must lie strictly between f_min and f_max",
                 f"f_min={self.f_min}, f_static={self.f_static}, f_max={self.f_max}")

    def as_array(self):
        """Kernel vector (``bsrtrack.kernels.thrust.THRUSTERS``), packed by name."""
        return THRUSTERS.pack({"a": self.a, "f_static": self.f_static, "f_min": self.f_min,
                               "f_max": self.f_max})

    @property
    def surge_limit(self):
        """Largest surge force [N] with no yaw moment: ``4 min(f_max - f_s, f_s - f_min)``."""
        return 4.0 * min(self.f_max - self.f_static, self.f_static - self.f_min)

    @property
    def yaw_limit(self):
        """Largest yaw moment [N m] with no surge force: ``a`` times ``surge_limit``."""
        return self.a * self.surge_limit


class Allocation(NamedTuple):
    """Result of ``allocate_report``."""

    forces: np.ndarray  #: [f1, f2, f3, f4] [N]
    scale: float  #: factor applied to the demand (1.0: feasible)
    tau_u: float  #: delivered surge force [N]
    tau_r: float  #: delivered yaw moment [N m]

    @property
    def saturated(self):
        """True when the demand had to be scaled down."""
        return self.scale < 1.0


def allocate_report(tau_u, tau_r, params=ThrusterParams()):
    """Allocate a demand and report whether and how much it was scaled.

    See `allocate`.
    """
    if not isinstance(params, ThrusterParams):
        raise InputError(f"params must be a ThrusterParams, got {type(params).__name__}")
    tu_dem = scalar(tau_u, "tau_u", finite_only=False)
    tr_dem = scalar(tau_r, "tau_r", finite_only=False)
    forces = np.empty(4)
    scale = allocate_kernel(tu_dem, tr_dem, params.as_array(), forces)
    tu, tr = wrench_kernel(forces, params.a)
    return Allocation(forces, scale, tu, tr)


def allocate(tau_u, tau_r, a=0.0275, f_static=1.0, f_min=0.0, f_max=2.0):
    """Propeller forces ``[f1, f2, f3, f4]`` [N] for a demanded wrench (eq. 6-8).

    A demand outside the feasible set ``|tau_u| + |tau_r/a| <= 4c``, with
    ``c = min(f_max - f_static, f_static - f_min)``, is scaled
    proportionally (direction kept) onto its boundary.  With the paper's
    bounds ``c = f_static`` and this is eq. (8).  Infinite or huge demands
    saturate the same way (an infinite component takes the whole margin,
    its sign kept); a NaN demand raises `InputError`.

    Parameters
    ----------
    tau_u : float
        Demanded surge force [N].
    tau_r : float
        Demanded yaw moment [N m].
    a, f_static, f_min, f_max : float
        See `ThrusterParams`.

    Returns
    -------
    ndarray, shape (4,)
    """
    return allocate_report(tau_u, tau_r, ThrusterParams(a, f_static, f_min, f_max)).forces


def wrench(forces, a=0.0275):
    """Surge force [N] and yaw moment [N m] of four propeller forces, eq. (5).

    ``forces`` must be 4 finite numbers and ``a`` finite and > 0 [m].
    """
    f = vector(forces, 4, "forces", "[f1, f2, f3, f4]")
    arm = scalar(a, "a")
    if arm <= 0:
        raise InputError(f"a must be > 0 m, got {a!r}")
    return wrench_kernel(f, arm)


@dataclass(frozen=True)
class Propellers:
    """How the propellers deliver the allocator's forces (plant side).

    All zero (the default): ideal propellers, as in the paper.

    Attributes
    ----------
    time_constant : float
        First-order response time constant [s].
    rate_limit : float
        Largest change of a propeller force [N/s] (0: none).
    deadzone : float
        Commands with ``|f| < deadzone`` deliver no thrust [N].
    fail_index : int
        Propeller that fails (1-4), 0 for none.
    fail_time : float
        When it fails [s].
    fail_mode : {"dead", "stuck"}
        Dead: 0 N from then on; stuck: ``fail_value`` from then on.
    fail_value : float
        Force of a stuck propeller [N].
    """

    time_constant: float = 0.0
    rate_limit: float = 0.0
    deadzone: float = 0.0
    fail_index: int = 0
    fail_time: float = 0.0
    fail_mode: str = "dead"
    fail_value: float = 0.0

    def __post_init__(self):
        nonnegative(self, "time_constant", "rate_limit", "deadzone", "fail_time")
        finite(self, "fail_value")
        choice(self, "fail_mode", ("dead", "stuck"))
        integer(self, "fail_index", 0, 4)  # 0: none

    def as_array(self):
        """Kernel vector (``bsrtrack.kernels.actuators``)."""
        from .kernels import actuators as A
        return A.PROPELLERS.pack({
            "tau": self.time_constant, "rate": self.rate_limit, "deadzone": self.deadzone,
            "fail_index": self.fail_index - 1, "fail_time": self.fail_time,
            "fail_mode": A.FAIL_DEAD if self.fail_mode == "dead" else A.FAIL_STUCK,
            "fail_value": self.fail_value})
