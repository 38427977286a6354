"""Yaw limits from the allocator, path feasibility, time scaling (hand-derived values)."""

import math

import numpy as np
import pytest

from bsrtrack.errors import ConfigError
from bsrtrack.kernels.reference import AXR, RR, VXR, XR
from bsrtrack.model import BSRParams
from bsrtrack.thrusters import ThrusterParams
from bsrtrack.trajectories import (
    Circle,
    FigureEight,
    TimeScaled,
    Waypoints,
    check_feasible,
    feasible_or_scaled,
    yaw_limits,
)

P, T = BSRParams(), ThrusterParams()


def test_yaw_limits_of_the_paper():
    # |tau_r| <= 4 * min(2 - 1, 1 - 0) * 0.0275 = 0.11 N m; / d33 = 0.24, / m33 = 4.
    r, a = yaw_limits(P, T)
    assert r == pytest.approx(0.11 / 0.24) and a == pytest.approx(0.11 / 4.0)


def test_circle_turn_rate_is_omega():
    ok, _ = check_feasible(Circle(radius=1.0, omega=0.1), 100.0, P, T)
    assert ok
    # 0.4 rad/s > 0.8 * 0.458: refused, and the message names the yaw-rate limit.
    ok, msg = check_feasible(Circle(radius=0.5, omega=0.4), 100.0, P, T)
    assert not ok and "yaw-rate limit 0.458" in msg


def test_square_corners_break_the_yaw_acceleration_limit():
    square = Waypoints(points=((0, 0), (2, 0), (2, 2), (0, 2)), speed=0.1, accel=0.02)
    ok, msg = check_feasible(square, 100.0, P, T)
    assert not ok and "yaw-acceleration limit 0.0275" in msg
    with pytest.raises(ConfigError, match="infeasible trajectory"):
        feasible_or_scaled(square, 100.0, P, T)


def test_time_scaling_divides_rates():
    base = FigureEight(size=1.5, omega=0.05)
    slow = TimeScaled(base, 2.0)
    t = np.linspace(0, 50, 11)
    a, b = base.table(t / 2.0), slow.table(t)
    np.testing.assert_allclose(b[:, XR], a[:, XR])
    np.testing.assert_allclose(b[:, VXR], a[:, VXR] / 2)
    np.testing.assert_allclose(b[:, AXR], a[:, AXR] / 4)
    np.testing.assert_allclose(b[:, RR], a[:, RR] / 2)


def test_infeasible_circle_is_scaled_to_the_limit():
    fast = Circle(radius=0.5, omega=0.8)  # 0.8 rad/s: 0.8 / (0.8 * 0.458) = 2.18x too fast
    traj, msg = feasible_or_scaled(fast, 100.0, P, T, scale=True)
    assert isinstance(traj, TimeScaled) and "time-scaled" in msg
    assert traj.factor == pytest.approx(0.8 / (0.8 * 0.11 / 0.24), rel=1e-4)
    assert check_feasible(traj, 100.0 * traj.factor, P, T)[0]
    assert math.isclose(feasible_or_scaled(Circle(), 100.0, P, T)[0].radius, 1.0)


def test_a_current_turns_the_course_through_the_water():
    # Circle R = 1 m at w = 0.1 rad/s in a current c along x: the course of
    # v - c turns at (R^2 w^3 + c R w^2 sin th) / |v - c|^2, fastest where the
    # water speed is smallest (sin th = -1): R w^2 / (R w - c).
    circle = Circle(radius=1.0, omega=0.1)
    from bsrtrack.trajectories import _heading_profile
    r, _ = _heading_profile(circle, 2 * math.pi / 0.1, 0.01, current=(0.05, 0.0))
    assert np.abs(r).max() == pytest.approx(0.01 / 0.05, rel=1e-3)
    assert np.abs(r).min() == pytest.approx(0.01 / 0.15, rel=1e-3)
    assert check_feasible(circle, 100.0, P, T, current=(0.03, 0.0))[0]
    # c = 0.09 m/s: 0.01 / 0.01 = 1 rad/s, above 0.8 x 0.458 rad/s.
    ok, msg = check_feasible(circle, 100.0, P, T, current=(0.09, 0.0))
    assert not ok and "current the course through the water turns at" in msg
    assert float(msg.split("turns at ")[1].split()[0]) == pytest.approx(1.0, rel=2e-3)
    # No current: the path heading's own rate, unchanged.
    assert check_feasible(circle, 100.0, P, T, current=(0.0, 0.0)) == check_feasible(
        circle, 100.0, P, T)
