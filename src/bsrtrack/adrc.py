"""ADRC blocks as Python objects over the compiled kernels.

``fhan`` and ``fal`` call the kernels of ``bsrtrack.kernels.adrc`` after
checking their arguments.  The classes hold state for use outside the
tracking framework (tests, notebooks, other plants); the framework itself
(``bsrtrack.controller``) runs the same kernels on a flat state vector.
Every function and method raises `bsrtrack.errors.InputError` (a
ValueError) for a non-numeric or non-finite argument, before any state
changes.
"""

from ._validate import nonnegative, positive, scalar
from .errors import ConfigError, InputError
from .kernels import adrc as K
from .kernels.adrc import (
    ESO_EULER,
    ESO_TEXTBOOK,
    ESO_ZOH,
    LAW_FAL,
    LAW_PD,
    eso_update,
    feedback,
    td_update,
)

__all__ = ["fhan", "fal", "TrackingDifferentiator", "LinearESO", "pd_law", "fal_law",
           "ESO_METHODS"]

#: ESO discretisations by name ("textbook": the Euler update, run after the
#: law with this step's input; see ``bsrtrack.kernels.tracking.adrc_step``).
ESO_METHODS = {"euler": ESO_EULER, "zoh": ESO_ZOH, "textbook": ESO_TEXTBOOK}


def _positive(value, name):
    out = scalar(value, name)
    if out <= 0:
        raise InputError(f"{name} must be > 0, got {value!r}")
    return out


def fhan(x1, x2, r0, h0):
    """Han's time-optimal synthesis function (Han 2009, eq. 19), ``d = r0 h0^2``.

    In its linear zone ``fhan = -(x1 + 2 h0 x2) / h0^2``.  ``x1, x2`` finite,
    ``r0, h0`` finite and > 0.
    """
    return K.fhan(scalar(x1, "x1"), scalar(x2, "x2"), _positive(r0, "r0"), _positive(h0, "h0"))


def fal(e, alpha, delta):
    """Han's power function: ``e / delta^(1-alpha)`` inside ``|e| <= delta``,
    ``|e|^alpha sign(e)`` outside.  ``e, alpha`` finite, ``delta`` > 0."""
    return K.fal(scalar(e, "e"), scalar(alpha, "alpha"), _positive(delta, "delta"))


class TrackingDifferentiator:
    """Han's discrete tracking differentiator.

    ``v1`` tracks the input and ``v2`` estimates its derivative; in the
    linear zone of ``fhan`` this is the filter ``1 / (h0 s + 1)^2``, so on a
    ramp of speed V the output lags by ``2 h0 V``.

    Parameters
    ----------
    r0 : float
        Speed factor: bound on ``|dv2/dt|`` [unit/s^2].
    h0 : float
        Filter factor [s].
    h : float
        Integration step [s].
    v_max : float, optional
        Bound on ``|v2|`` [unit/s]; None for none.
    """

    def __init__(self, r0, h0, h, v_max=None):
        self.r0, self.h0, self.h = scalar(r0, "r0"), scalar(h0, "h0"), scalar(h, "h")
        self.v_max = 0.0 if v_max is None else scalar(v_max, "v_max")
        positive(self, "r0", "h0", "h")
        nonnegative(self, "v_max")
        self.v1 = self.v2 = 0.0

    def reset(self, v1, v2=0.0):
        """Set the state."""
        self.v1, self.v2 = scalar(v1, "v1"), scalar(v2, "v2")

    def update(self, v):
        """Advance one step toward input ``v``; returns ``(v1, v2)``."""
        self.v1, self.v2 = td_update(self.v1, self.v2, scalar(v, "v"), self.r0, self.h0,
                                     self.h, self.v_max)
        return self.v1, self.v2


class LinearESO:
    """Linear extended state observer for ``y'' = f + b0 u`` (Gao's bandwidth form).

    Parameters
    ----------
    wo : float
        Observer bandwidth [rad/s]: continuous poles at ``-wo`` (Euler) or
        discrete poles at ``exp(-wo h)`` (ZOH).
    b0 : float
        Input gain estimate [unit/s^2 per input unit].
    h : float
        Sampling period [s].
    method : {"euler", "zoh", "textbook"}
        Explicit Euler of the continuous observer, or the zero-order-hold
        current estimator (Miklosovic and Gao, 2006); "textbook" is the
        Euler update (the order, law before update, is the caller's).
    """

    def __init__(self, wo, b0, h, method="euler"):
        if method not in ESO_METHODS:
            raise ConfigError(f"LinearESO method must be one of {', '.join(ESO_METHODS)}, "
                              f"got {method!r}")
        self.wo, self.b0, self.h = scalar(wo, "wo"), scalar(b0, "b0"), scalar(h, "h")
        positive(self, "wo", "h")
        if self.b0 == 0:
            raise ConfigError(f"LinearESO.b0 must be a finite nonzero number, got {b0!r}")
        self.method = method
        self._code = ESO_METHODS[method]
        self.z = (0.0, 0.0, 0.0)

    def reset(self, y0, dy0=0.0, f0=0.0):
        """Set the estimates of ``y``, ``y'`` and the total disturbance ``f``."""
        self.z = (scalar(y0, "y0"), scalar(dy0, "dy0"), scalar(f0, "f0"))

    def update(self, y, u):
        """Correct with measurement ``y`` and input ``u`` of the last period.

        Returns ``(z1, z2, z3)``: estimates of ``y``, ``y'`` and ``f``.
        """
        self.z = eso_update(*self.z, scalar(y, "y"), scalar(u, "u"), self.b0, self.wo, self.h,
                            self._code)
        return self.z


def pd_law(e1, e2, kp, kd):
    """The PD law of eq. (13): ``kp e1 + kd e2``."""
    return feedback(scalar(e1, "e1"), scalar(e2, "e2"), scalar(kp, "kp"), scalar(kd, "kd"),
                    LAW_PD, 0.0, 0.0, 1.0)


def fal_law(e1, e2, kp, kd, a1, a2, delta):
    """Han's nonlinear feedback ``kp fal(e1, a1, delta) + kd fal(e2, a2, delta)``."""
    return feedback(scalar(e1, "e1"), scalar(e2, "e2"), scalar(kp, "kp"), scalar(kd, "kd"),
                    LAW_FAL, scalar(a1, "a1"), scalar(a2, "a2"), _positive(delta, "delta"))
