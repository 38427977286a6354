"""Reference trajectories (Section IV) as frozen specs over the kernel."""

import math
from dataclasses import dataclass

import numpy as np

from ._validate import finite, nonnegative, positive
from .kernels.trajectory import KIND_CIRCLE, KIND_STRAIGHT, N_TRAJ, reference_at

__all__ = ["Straight", "Circle", "TRAJECTORIES"]


class _Trajectory:
    def as_array(self):
        raise NotImplementedError

    def __call__(self, t):
        """Reference ``(xr, yr, xr', yr')`` at time ``t`` [s]."""
        return reference_at(self.as_array(), float(t))

    def path_heading(self, t):
        """Path heading ``psi_r = atan2(yr', xr')`` [rad] at time ``t``."""
        _, _, vx, vy = self(t)
        return math.atan2(vy, vx)


@dataclass(frozen=True)
class Straight(_Trajectory):
    """Straight line from ``start`` [m] at ``heading`` [rad] and ``speed`` [m/s].

    Defaults: the paper's Section IV-A (start (-2, -2), pi/4, 0.15 m/s).
    """

    start: tuple = (-2.0, -2.0)
    heading: float = math.pi / 4
    speed: float = 0.15

    def __post_init__(self):
        finite(self, "start", "heading")
        nonnegative(self, "speed")

    def as_array(self):
        tp = np.zeros(N_TRAJ)
        tp[:5] = (KIND_STRAIGHT, self.start[0], self.start[1], self.heading,
                  self.speed)
        return tp


@dataclass(frozen=True)
class Circle(_Trajectory):
    """Circle of ``radius`` [m] about ``center`` [m], angular rate ``omega`` [rad/s]
    (counter-clockwise when positive), at polar angle ``phase`` [rad] at t = 0.

    Defaults: the paper's Section IV-B (centre (0, 0), R = 1 m, 0.1 rad/s,
    starting at (1, 0)).
    """

    center: tuple = (0.0, 0.0)
    radius: float = 1.0
    omega: float = 0.1
    phase: float = 0.0

    def __post_init__(self):
        finite(self, "center", "omega", "phase")
        positive(self, "radius")

    def as_array(self):
        tp = np.zeros(N_TRAJ)
        tp[:6] = (KIND_CIRCLE, self.center[0], self.center[1], self.radius, self.omega,
                  self.phase)
        return tp


#: Trajectory kinds by their name in scenario files.
TRAJECTORIES = {"straight": Straight, "circle": Circle}
