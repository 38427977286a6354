"""The global camera that gives the controller its pose."""

from dataclasses import dataclass

from ._validate import fail, finite, integer, length, nonnegative
from .errors import ConfigError
from .kernels import camera as C

__all__ = ["Camera", "check_camera_rate"]


def check_camera_rate(rate, control_rate):
    """Samples per control period for a camera at ``rate`` [Hz] (0: every period).

    Raises ConfigError (naming ``camera.rate``) unless the control rate is
    a whole multiple of the camera rate.
    """
    if rate == 0:
        return 1
    ratio = control_rate / rate
    if ratio < 1 or abs(ratio - round(ratio)) > 1e-9 * ratio:
        raise ConfigError(f"camera.rate must divide the control rate {control_rate:g} Hz "
                          f"(e.g. {control_rate / 2:g} or {control_rate:g}), got {rate!r}")
    return round(ratio)


@dataclass(frozen=True)
class Camera:
    """Camera model (the controller sees only the camera).

    Attributes
    ----------
    rate : float
        Samples per second [Hz]; 0 means one per control period.  The
        control rate must be a whole multiple of it.
    noise : tuple
        Gaussian standard deviations on ``(x [m], y [m], psi [rad])``.
    latency : int
        Samples between taking a pose and delivering it (at most 15).
    dropout : float
        Probability that a sample is lost (the controller keeps the last
        pose it received).
    """

    rate: float = 0.0
    noise: tuple = (0.0, 0.0, 0.0)
    latency: int = 0
    dropout: float = 0.0

    def __post_init__(self):
        finite(self, "noise", "rate")
        nonnegative(self, "rate", "dropout")
        length(self, "noise", 3, "3 numbers >= 0 [x, y, psi]")
        if min(self.noise) < 0:
            fail(self, "noise", "must be 3 numbers >= 0 [x, y, psi]", self.noise)
        integer(self, "latency", 0, C.MAX_LATENCY)
        if self.dropout >= 1:
            fail(self, "dropout", "must be < 1", self.dropout)

    def as_array(self, control_rate):
        """Kernel vector for a controller running at ``control_rate`` [Hz]."""
        sx, sy, spsi = self.noise
        return C.CAMERA.pack({"ratio": check_camera_rate(self.rate, control_rate), "sx": sx,
                              "sy": sy, "spsi": spsi, "latency": self.latency,
                              "dropout": self.dropout})
