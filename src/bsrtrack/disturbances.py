"""External disturbance forces (Table I)."""

from dataclasses import dataclass

import numpy as np

from ._validate import choice, nonnegative
from .errors import ConfigError
from .kernels.loop import N_DIST

__all__ = ["UniformDisturbance"]


@dataclass(frozen=True)
class UniformDisturbance:
    """Table I: ``tau_d = amplitude * (rand - 0.5)`` on each axis.

    Draws are uniform on ``[-amplitude/2, amplitude/2)``, independent per
    axis, from a counter-based stream keyed by the run's seed.  They are
    redrawn every ``hold`` control periods (default 1: every 20 ms) and held
    constant in between (zero-order hold over the plant's substeps).

    Table I's formula is used as printed; the text's "variance of 0.1" would
    be a different (and much larger) amplitude, see docs/paper-notes.md.

    Attributes
    ----------
    tau_u, tau_v : float
        Surge and sway amplitudes [N].
    tau_r : float
        Yaw amplitude [N m].
    hold : int
        Control periods each draw is held for.
    kind : {"uniform", "none"}
        "none" switches the disturbance off.
    """

    tau_u: float = 0.1
    tau_v: float = 0.1
    tau_r: float = 0.008
    hold: int = 1
    kind: str = "uniform"

    def __post_init__(self):
        nonnegative(self, "tau_u", "tau_v", "tau_r")
        choice(self, "kind", ("uniform", "none"))
        if not (isinstance(self.hold, int) and self.hold >= 1):
            raise ConfigError(f"disturbance.hold must be an integer >= 1, got {self.hold!r}")

    def as_array(self):
        dp = np.zeros(N_DIST)
        if self.kind == "uniform":
            dp[:3] = (self.tau_u, self.tau_v, self.tau_r)
        dp[3] = self.hold
        return dp
