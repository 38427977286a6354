"""The global camera that gives the controller its pose."""

from dataclasses import dataclass

from ._validate import finite, nonnegative
from .errors import ConfigError
from .kernels import camera as C

__all__ = ["Camera"]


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
        if len(self.noise) != 3 or min(self.noise) < 0:
            raise ConfigError(f"camera.noise must be 3 numbers >= 0, got {self.noise!r}")
        if not (isinstance(self.latency, int) and 0 <= self.latency <= C.MAX_LATENCY):
            raise ConfigError(f"camera.latency must be an integer from 0 to {C.MAX_LATENCY}, "
                              f"got {self.latency!r}")
        if self.dropout >= 1:
            raise ConfigError(f"camera.dropout must be < 1, got {self.dropout!r}")

    def as_array(self, control_rate):
        """Kernel vector for a controller running at ``control_rate`` [Hz]."""
        ratio = 1 if self.rate == 0 else control_rate / self.rate
        if self.rate and (ratio < 1 or abs(ratio - round(ratio)) > 1e-9):
            raise ConfigError(f"camera.rate {self.rate} Hz must divide the control rate "
                              f"{control_rate} Hz (e.g. {control_rate / 2:g} or {control_rate:g})")
        sx, sy, spsi = self.noise
        return C.CAMERA.pack({"ratio": round(ratio), "sx": sx, "sy": sy, "spsi": spsi,
                              "latency": self.latency, "dropout": self.dropout})
