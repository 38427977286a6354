"""ADRC blocks as Python objects over the compiled kernels.

``fhan`` and ``fal`` are the kernels themselves.  The classes hold state
for use outside the tracking framework (tests, notebooks, other plants);
the framework itself (``bsrtrack.controller``) runs the same kernels on a
flat state vector.
"""

from ._validate import nonnegative, positive
from .errors import ConfigError
from .kernels.adrc import (
    ESO_EULER,
    ESO_TEXTBOOK,
    ESO_ZOH,
    LAW_FAL,
    LAW_PD,
    eso_update,
    fal,
    feedback,
    fhan,
    td_update,
)

__all__ = ["fhan", "fal", "TrackingDifferentiator", "LinearESO", "pd_law", "fal_law",
           "ESO_METHODS"]

#: ESO discretisations by name ("textbook": the Euler update, run after the
#: law with this step's input; see ``bsrtrack.kernels.tracking.adrc_step``).
ESO_METHODS = {"euler": ESO_EULER, "zoh": ESO_ZOH, "textbook": ESO_TEXTBOOK}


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
        self.r0, self.h0, self.h = float(r0), float(h0), float(h)
        self.v_max = 0.0 if v_max is None else float(v_max)
        positive(self, "r0", "h0", "h")
        nonnegative(self, "v_max")
        self.v1 = self.v2 = 0.0

    def reset(self, v1, v2=0.0):
        """Set the state."""
        self.v1, self.v2 = float(v1), float(v2)

    def update(self, v):
        """Advance one step toward input ``v``; returns ``(v1, v2)``."""
        self.v1, self.v2 = td_update(self.v1, self.v2, float(v), self.r0, self.h0,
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
        self.wo, self.b0, self.h = float(wo), float(b0), float(h)
        positive(self, "wo", "h")
        self.method = method
        self._code = ESO_METHODS[method]
        self.z = (0.0, 0.0, 0.0)

    def reset(self, y0, dy0=0.0, f0=0.0):
        """Set the estimates of ``y``, ``y'`` and the total disturbance ``f``."""
        self.z = (float(y0), float(dy0), float(f0))

    def update(self, y, u):
        """Correct with measurement ``y`` and input ``u`` of the last period.

        Returns ``(z1, z2, z3)``: estimates of ``y``, ``y'`` and ``f``.
        """
        self.z = eso_update(*self.z, float(y), float(u), self.b0, self.wo, self.h,
                            self._code)
        return self.z


def pd_law(e1, e2, kp, kd):
    """The PD law of eq. (13): ``kp e1 + kd e2``."""
    return feedback(float(e1), float(e2), float(kp), float(kd), LAW_PD, 0.0, 0.0, 1.0)


def fal_law(e1, e2, kp, kd, a1, a2, delta):
    """Han's nonlinear feedback ``kp fal(e1, a1, delta) + kd fal(e2, a2, delta)``."""
    return feedback(float(e1), float(e2), float(kp), float(kd), LAW_FAL, float(a1),
                    float(a2), float(delta))
