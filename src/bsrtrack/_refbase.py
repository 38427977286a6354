"""What every reference trajectory shares: the reference rows, the trapezoidal
speed profile, coordinate checks and the base class (``bsrtrack.trajectories``
and ``bsrtrack.missions`` build on it)."""

import math

import numpy as np

from .errors import ConfigError
from .kernels.reference import AXR, AYR, N_REF, PSIR, RR, VXR, VYR, XR, YR

#: Largest coordinate a trajectory may reach [m]: far beyond any workspace, far
#: below where splines and differences of float64 overflow.
MAX_COORDINATE = 1e6


def _check_points(values, what):
    """Raise ConfigError unless every value is finite and within +-MAX_COORDINATE."""
    if not np.all(np.isfinite(values)) or np.any(np.abs(values) > MAX_COORDINATE):
        raise ConfigError(f"{what} must be finite and within +-{MAX_COORDINATE:g} m")


def reference_table(x, y, vx, vy, ax, ay):
    """Assemble reference rows from position, velocity and acceleration arrays.

    The path heading is ``atan2(vy, vx)`` (held where the speed is below
    1e-9 m/s) and its rate ``(vx ay - vy ax) / (vx^2 + vy^2)``.
    """
    n = len(x)
    tab = np.empty((n, N_REF))
    tab[:, XR], tab[:, YR], tab[:, VXR], tab[:, VYR], tab[:, AXR], tab[:, AYR] = (
        x, y, vx, vy, ax, ay)
    speed2 = vx * vx + vy * vy
    moving = speed2 > 1e-18
    heading = np.arctan2(vy, vx)
    if not moving.all():
        idx = np.where(moving, np.arange(n), 0)
        np.maximum.accumulate(idx, out=idx)
        heading = heading[idx]
    tab[:, PSIR] = heading
    tab[:, RR] = np.where(moving, (vx * ay - vy * ax) / np.where(moving, speed2, 1.0), 0.0)
    return tab


def trapezoid(t, length, speed, accel):
    """Trapezoidal speed profile over a path of ``length`` [m]: from rest with
    ``accel`` [m/s^2] up to ``speed`` [m/s], cruise, and to rest at the end
    (a triangle when the path is too short to reach ``speed``).

    Returns
    -------
    (s, ds, dds, T)
        Arc length [m], speed [m/s] and its rate [m/s^2] at the times ``t``
        [s] (held at the end after ``T``), and the time ``T`` [s] it ends.
    """
    L, V, a = length, speed, accel
    t_acc = V / a
    if a * t_acc * t_acc > L:  # triangular profile
        t_acc = math.sqrt(L / a)
        V = a * t_acc
    d_acc = 0.5 * a * t_acc * t_acc
    t_cruise = (L - 2 * d_acc) / V
    T = 2 * t_acc + t_cruise
    t = np.clip(t, 0.0, T)
    s = np.where(t < t_acc, 0.5 * a * t * t,
                 np.where(t < t_acc + t_cruise, d_acc + V * (t - t_acc),
                          L - 0.5 * a * (T - t) ** 2))
    ds = np.where(t < t_acc, a * t, np.where(t < t_acc + t_cruise, V, a * (T - t)))
    dds = np.where(t < t_acc, a, np.where(t < t_acc + t_cruise, 0.0, -a))
    dds = np.where(t >= T, 0.0, dds)
    return s, ds, dds, T


class _Trajectory:
    def table(self, t):
        """Reference rows, shape (len(t), N_REF), at times ``t`` [s]."""
        raise NotImplementedError

    def __call__(self, t):
        """``(xr, yr, xr', yr')`` at time ``t`` [s]."""
        row = self.table(np.array([float(t)]))[0]
        return row[XR], row[YR], row[VXR], row[VYR]

    def path_heading(self, t):
        """Path heading ``psi_r = atan2(yr', xr')`` [rad] at time ``t``."""
        return float(self.table(np.array([float(t)]))[0, PSIR])
