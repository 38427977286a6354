"""Reference trajectories with analytic position and velocity.

Trajectory vector ``tp = [kind, ...]``:

- ``KIND_STRAIGHT``: ``[kind, x0, y0, theta, speed]``, from ``(x0, y0)`` at
  heading ``theta`` [rad] and ``speed`` [m/s].
- ``KIND_CIRCLE``: ``[kind, cx, cy, radius, omega, phase]``, counter-clockwise
  for ``omega > 0`` [rad/s], at angle ``phase`` [rad] when t = 0.
"""

import math

from numba import njit

KIND_STRAIGHT, KIND_CIRCLE = 0, 1
N_TRAJ = 6


@njit(cache=True)
def reference_at(tp, t):
    """Reference ``(xr, yr, xr', yr')`` at time ``t`` [s]."""
    if tp[0] == KIND_CIRCLE:
        cx, cy, rad, om, ph = tp[1], tp[2], tp[3], tp[4], tp[5]
        ang = om * t + ph
        c, s = math.cos(ang), math.sin(ang)
        return cx + rad * c, cy + rad * s, -rad * om * s, rad * om * c
    x0, y0, th, speed = tp[1], tp[2], tp[3], tp[4]
    vx, vy = speed * math.cos(th), speed * math.sin(th)
    return x0 + vx * t, y0 + vy * t, vx, vy
