"""Baseline controllers on the same allocator and sampling: PID and sliding mode.

Both are compiled (``bsrtrack.kernels.pid``, ``bsrtrack.kernels.smc``), use
the paper's structure (X and Y channels combined by eq. 16, a yaw channel
toward the azimuth or the LOS heading), and see only the camera pose.  The
NMPC baseline is in ``bsrtrack.nmpc``.
"""

from dataclasses import dataclass, field

import numpy as np

from ._validate import choice, nonnegative, positive
from .contract import CompiledController
from .controller import YAW_MODES
from .kernels import controllers as KC
from .kernels import pid as P
from .kernels import smc as S
from .model import BSRParams

__all__ = ["PIDGains", "PIDConfig", "SMCGains", "SMCConfig"]


@dataclass(frozen=True)
class _GuidedConfig:
    """What both baselines share: rate filter and yaw guidance."""

    derivative_filter: float = 0.1
    yaw_reference: str = "los"
    los_gain: float = 0.15

    compiled = True

    def __post_init__(self):
        nonnegative(self, "derivative_filter", "los_gain")
        choice(self, "yaw_reference", tuple(YAW_MODES))

    def make(self, thrusters=None, period=0.02, model=None, trajectory=None):
        return CompiledController(self, thrusters, period, model)


@dataclass(frozen=True)
class PIDGains:
    """One PID channel: ``kp e + ki int(e) + kd e'`` [N or N m per unit].

    ``i_limit`` bounds the integral of the error [unit s].
    """

    kp: float = 2.0
    ki: float = 0.1
    kd: float = 4.0
    i_limit: float = 1.0

    def __post_init__(self):
        nonnegative(self, "kp", "ki", "kd", "i_limit")


def _pid_yaw():
    # Sized to the 0.11 N m torque limit: m33 wc^2, 2 m33 wc with wc = 0.3 rad/s.
    return PIDGains(kp=0.36, ki=0.01, kd=2.4, i_limit=2.0)


@dataclass(frozen=True)
class PIDConfig(_GuidedConfig):
    """PID baseline with integral anti-windup (see ``bsrtrack.kernels.pid``).

    Attributes
    ----------
    x, y, yaw : PIDGains
    derivative_filter : float
        Time constant of the finite-difference rate filter [s].
    yaw_reference : {"azimuth", "los"}
    los_gain : float
        [1/s].
    """

    x: PIDGains = field(default_factory=PIDGains)
    y: PIDGains = field(default_factory=PIDGains)
    yaw: PIDGains = field(default_factory=_pid_yaw)

    reference_size = 4  # the derivative term uses the reference velocity

    def as_array(self, period, model=None):
        values = {"type": KC.TYPE_PID, "h": period, "tf": self.derivative_filter,
                  "yaw_mode": YAW_MODES[self.yaw_reference], "los_gain": self.los_gain}
        for name in ("x", "y", "yaw"):
            g = getattr(self, name)
            values.update({f"{name}_kp": g.kp, f"{name}_ki": g.ki, f"{name}_kd": g.kd,
                           f"{name}_i_limit": g.i_limit})
        return P.PID_PARAMS.pack(values, np.zeros(KC.N_CTRL_PARAMS))


@dataclass(frozen=True)
class SMCGains:
    """One sliding-mode channel: surface slope ``lam`` [1/s], switching gain
    ``gain`` [unit/s^2] and boundary-layer width ``phi`` [unit/s]."""

    lam: float = 0.5
    gain: float = 0.2
    phi: float = 0.1

    def __post_init__(self):
        positive(self, "lam", "phi")
        nonnegative(self, "gain")


def _smc_yaw():
    return SMCGains(lam=0.3, gain=0.01, phi=0.05)


@dataclass(frozen=True)
class SMCConfig(_GuidedConfig):
    """Sliding-mode baseline with a boundary layer (see ``bsrtrack.kernels.smc``).

    Uses the scenario's nominal ``model`` (m11, d11, m33, d33).

    Attributes
    ----------
    x, y, yaw : SMCGains
    derivative_filter : float
        Time constant of the finite-difference rate filter [s].
    yaw_reference : {"azimuth", "los"}
    los_gain : float
        [1/s].
    """

    x: SMCGains = field(default_factory=SMCGains)
    y: SMCGains = field(default_factory=SMCGains)
    yaw: SMCGains = field(default_factory=_smc_yaw)

    reference_size = 6  # the sliding surface uses the reference acceleration

    def as_array(self, period, model=None):
        m = model or BSRParams()
        values = {"type": KC.TYPE_SMC, "m11": m.m11, "d11": m.d11, "m33": m.m33,
                  "d33": m.d33, "h": period, "tf": self.derivative_filter,
                  "yaw_mode": YAW_MODES[self.yaw_reference], "los_gain": self.los_gain}
        for name in ("x", "y", "yaw"):
            g = getattr(self, name)
            values.update({f"{name}_lam": g.lam, f"{name}_gain": g.gain, f"{name}_phi": g.phi})
        return S.SMC_PARAMS.pack(values, np.zeros(KC.N_CTRL_PARAMS))
