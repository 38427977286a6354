"""One clock for the controller and the SITL robot, optionally faster than real time."""

import time

from ..errors import ConfigError

__all__ = ["Clock"]


class Clock:
    """Seconds on the machine's monotonic clock, times ``scale``.

    ``CLOCK_MONOTONIC`` is shared by every process on a machine, so a
    ``serve`` and a ``sitl`` started with the same ``scale`` read the same
    time: the robot's pose stamps and the controller's receive times are
    comparable (the pose's age is its latency), and at ``scale = 10`` a
    150 s scenario runs in 15 s of wall time.

    Parameters
    ----------
    scale : float
        Simulated seconds per wall-clock second (1: real time).
    """

    def __init__(self, scale=1.0):
        if not (isinstance(scale, (int, float)) and 0 < scale <= 1000):
            raise ConfigError(f"--time-scale must be a number in (0, 1000], got {scale!r}")
        self.scale = float(scale)

    def now(self):
        """Current time [s] (scaled)."""
        return time.monotonic_ns() * 1e-9 * self.scale

    def wall(self, dt):
        """Wall-clock seconds for a scaled interval ``dt`` [s]."""
        return dt / self.scale
