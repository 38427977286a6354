"""The paper's tracking framework (Section III) as a controller object.

``ADRCController.step`` runs the compiled kernel
``bsrtrack.kernels.tracking.adrc_step``: the same code the simulator and the
batch engine run, so it can be called at 50 Hz on a real robot.
"""

from dataclasses import dataclass, field

import numpy as np

from ._validate import choice, nonnegative, positive
from .adrc import ESO_METHODS
from .errors import ConfigError
from .kernels import tracking as K
from .kernels.adrc import LAW_FAL, LAW_PD
from .thrusters import ThrusterParams
from .units import to_radians

__all__ = ["ChannelGains", "ADRCConfig", "ADRCController"]

_LAWS = {"pd": LAW_PD, "fal": LAW_FAL}
_INPUTS = {"applied": K.INPUT_APPLIED, "commanded": K.INPUT_COMMANDED}
_YAW_MODES = {"azimuth": K.YAW_AZIMUTH, "los": K.YAW_LOS}
_TD_INITS = {"measured": K.TD_INIT_MEASURED, "reference": K.TD_INIT_REFERENCE}


@dataclass(frozen=True)
class ChannelGains:
    """TD, ESO and feedback parameters of one ADRC channel (Table II).

    Attributes
    ----------
    r0 : float
        TD speed factor [unit/s^2].
    h0 : float
        TD filter factor [s].
    h : float
        TD integration step [s].
    v_max : float
        Bound on the TD's derivative output [unit/s]; 0 for none.
    kp, kd : float
        Feedback gains [1/s^2, 1/s].
    wo : float
        ESO bandwidth [rad/s].
    b0 : float
        Input gain estimate [unit/s^2 per N or N m].
    feedback : {"pd", "fal"}
        Linear PD of eq. (13), or Han's fal-based law with ``a1, a2, delta``.
    a1, a2, delta : float
        fal exponents and linear-zone width [unit].
    units : {"rad", "deg"}
        Angle unit of ``r0``, ``b0``, ``v_max`` and ``delta`` (yaw channel):
        "deg" reads them per degree and converts them to radians.
    """

    r0: float = 2.0
    h0: float = 0.3
    h: float = 0.02
    v_max: float = 0.0
    kp: float = 4.0
    kd: float = 4.0
    wo: float = 8.0
    b0: float = 0.24
    feedback: str = "pd"
    a1: float = 0.25
    a2: float = 1.5
    delta: float = 0.14
    units: str = "rad"

    def __post_init__(self):
        positive(self, "r0", "h0", "h", "wo", "delta", "a1", "a2")
        nonnegative(self, "v_max", "kp", "kd")
        choice(self, "feedback", tuple(_LAWS))
        choice(self, "units", ("rad", "deg"))
        if self.b0 == 0 or not np.isfinite(self.b0):
            raise ConfigError(f"ChannelGains.b0 must be a finite nonzero number, got {self.b0!r}")

    def as_array(self):
        """Kernel block (``bsrtrack.kernels.tracking`` fields ``R0 .. DELTA``)."""
        u = self.units
        return np.array([
            to_radians(self.r0, u), self.h0, self.h, to_radians(self.v_max, u),
            self.kp, self.kd, self.wo, to_radians(self.b0, u), _LAWS[self.feedback],
            self.a1, self.a2, to_radians(self.delta, u), 0.0, 0.0, 0.0,  # ESO gains
        ])


def _yaw_defaults():
    return ChannelGains(r0=200.0, h0=0.5, kp=25.0, kd=10.0, wo=20.0, b0=16.55)


@dataclass(frozen=True)
class ADRCConfig:
    """The three-ADRC framework and its implementation choices.

    Attributes
    ----------
    x, y, yaw : ChannelGains
        Table II, row by row.
    eso : {"euler", "zoh"}
        ESO discretisation (the paper does not say).
    eso_input : {"applied", "commanded"}
        Feed the ESOs the wrench delivered after allocation, or each
        channel's own command (eq. 11).
    yaw_reference : {"azimuth", "los"}
        The paper's azimuth beta, or the line-of-sight blend
        ``atan2(yr' + kb e_y, xr' + kb e_x)``.
    los_gain : float
        ``kb`` of the line-of-sight blend [1/s].
    td_init : {"measured", "reference"}
        Where the TDs start: at the measured pose, or at the reference.
    """

    x: ChannelGains = field(default_factory=ChannelGains)
    y: ChannelGains = field(default_factory=ChannelGains)
    yaw: ChannelGains = field(default_factory=_yaw_defaults)
    eso: str = "zoh"
    eso_input: str = "applied"
    yaw_reference: str = "azimuth"
    los_gain: float = 0.15
    td_init: str = "measured"

    def __post_init__(self):
        choice(self, "eso", tuple(ESO_METHODS))
        choice(self, "eso_input", tuple(_INPUTS))
        choice(self, "yaw_reference", tuple(_YAW_MODES))
        choice(self, "td_init", tuple(_TD_INITS))
        nonnegative(self, "los_gain")

    def as_array(self, period):
        """Kernel parameter vector for control period ``period`` [s]."""
        cp = np.zeros(K.N_CTRL_PARAMS)
        cp[K.CH_X:K.CH_X + K.N_CHANNEL] = self.x.as_array()
        cp[K.CH_Y:K.CH_Y + K.N_CHANNEL] = self.y.as_array()
        cp[K.CH_YAW:K.CH_YAW + K.N_CHANNEL] = self.yaw.as_array()
        cp[K.G_H] = period
        cp[K.G_ESO_METHOD] = ESO_METHODS[self.eso]
        cp[K.G_ESO_INPUT] = _INPUTS[self.eso_input]
        cp[K.G_YAW_MODE] = _YAW_MODES[self.yaw_reference]
        cp[K.G_LOS_GAIN] = self.los_gain
        cp[K.G_TD_INIT] = _TD_INITS[self.td_init]
        K.fill_eso_gains(cp)
        return cp


class ADRCController:
    """The X, Y and yaw ADRCs with the thrust allocator, for a real loop.

    Parameters
    ----------
    config : ADRCConfig
    thrusters : ThrusterParams
    period : float
        Control period [s] (0.02 for the paper's 50 Hz).

    Examples
    --------
    >>> ctrl = ADRCController(ADRCConfig(), period=0.02)
    >>> ctrl.reset(pose=(-1.0, -2.0, 0.785), reference=(-2.0, -2.0, 0.106, 0.106))
    >>> forces = ctrl.step(0.0, (-1.0, -2.0, 0.785), (-2.0, -2.0, 0.106, 0.106))
    """

    def __init__(self, config=None, thrusters=None, period=0.02):
        if not period > 0:
            raise ConfigError(f"control period must be > 0 s, got {period!r}")
        self.config = config or ADRCConfig()
        self.thrusters = thrusters or ThrusterParams()
        self.period = float(period)
        self.params = self.config.as_array(self.period)
        self.q = self.thrusters.as_array()
        self.state = np.zeros(K.N_CTRL_STATE)
        self.output = np.zeros(K.N_CTRL_OUT)
        self._initialised = False

    @staticmethod
    def _ref4(reference):
        if len(reference) == 2:
            return float(reference[0]), float(reference[1]), 0.0, 0.0
        xr, yr, vxr, vyr = reference
        return float(xr), float(yr), float(vxr), float(vyr)

    def reset(self, pose, reference):
        """Initialise TDs and ESOs from the first pose and reference.

        Parameters
        ----------
        pose : sequence of 3 floats
            Measured ``(x, y, psi)`` [m, m, rad].
        reference : sequence of 2 or 4 floats
            ``(xr, yr)`` [m], optionally with ``(xr', yr')`` [m/s] (needed by
            the line-of-sight yaw reference).
        """
        x, y, psi = pose
        K.adrc_reset(self.state, self.params, float(x), float(y), float(psi),
                     *self._ref4(reference))
        self._initialised = True

    def step(self, t, pose, reference):
        """One control period: returns the propeller forces ``[f1..f4]`` [N].

        ``t`` [s] is accepted for the common controller interface; the ADRC
        does not use it.  The first call resets the controller if `reset`
        was not called.
        """
        if not self._initialised:
            self.reset(pose, reference)
        x, y, psi = pose
        xr, yr, vxr, vyr = self._ref4(reference)
        K.adrc_step(self.state, self.params, self.q, float(x), float(y), float(psi),
                    xr, yr, vxr, vyr, self.output)
        return self.output[:4].copy()

    @property
    def demanded_wrench(self):
        """``(tau_u, tau_r)`` asked of the allocator at the last step [N, N m]."""
        return self.output[K.O_TAU_U_DEM], self.output[K.O_TAU_R_DEM]

    @property
    def applied_wrench(self):
        """``(tau_u, tau_r)`` the propellers deliver after allocation [N, N m]."""
        return self.output[K.O_TAU_U], self.output[K.O_TAU_R]

    @property
    def scale(self):
        """Allocator scale at the last step (1.0: demand was feasible)."""
        return self.output[K.O_SCALE]
