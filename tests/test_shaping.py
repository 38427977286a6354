"""Reference shaping: clothoid corners, local time-scaling, the report, and that
feasible paths (every shipped scenario's) are left exactly as they are."""

import dataclasses
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from bsrtrack import load_scenario, simulate
from bsrtrack.kernels.reference import AXR, RR, VXR, VYR, XR, YR
from bsrtrack.model import BSRParams
from bsrtrack.scenario import list_scenarios
from bsrtrack.shaping import SHAPING_FRACTION, TimeWarped, shape
from bsrtrack.simulation import planned_trajectory, reference_for
from bsrtrack.thrusters import ThrusterParams
from bsrtrack.trajectories import (
    Circle,
    Lawnmower,
    Route,
    StationKeeping,
    check_feasible,
    violations,
    yaw_limits,
)

P, T = BSRParams(), ThrusterParams()
R_MAX, A_MAX = (0.8 * v for v in yaw_limits(P, T))


def test_feasible_paths_are_returned_as_they_are():
    c = Circle()
    traj, rep = shape(c, 150.0, P, T)
    assert traj is c and not rep.applied and rep.time_added == 0.0


@pytest.mark.parametrize("name", list_scenarios())
def test_shipped_scenarios_are_not_shaped(name):
    # The same object: the reference rows (and so the traces) are bit for bit
    # those of the unshaped path.
    sc = load_scenario(name)
    traj, rep = planned_trajectory(sc)
    assert traj is sc.trajectory and not rep.applied


def test_check_feasible_says_which_limit_breaks_where():
    r = Route(points=((0, 0), (4, 0), (4, 3)), radius=(1.0,), speed=0.1, accel=0.01)
    # The arc starts at s = 3 m: 10 s to reach 0.1 m/s over 0.5 m, then 25 s at
    # 0.1 m/s: t = 35 s; it ends pi/2 / 0.1 = 15.7 s later.  At both ends the
    # yaw rate steps by k V = 0.1 rad/s within one 0.05 s sample.
    found = violations(r, 100.0, P, T)
    assert [v.limit for v in found] == ["yaw acceleration"] * 2
    assert found[0].t_start == pytest.approx(34.95) and found[0].t_end == pytest.approx(35.0)
    assert found[1].t_start == pytest.approx(35 + 5 * math.pi, abs=0.06)
    assert found[0].value == pytest.approx(0.1 / 0.1)  # central difference: 0.1 over 2 h
    assert found[0].bound == pytest.approx(A_MAX)
    ok, msg = check_feasible(r, 100.0, P, T)
    assert not ok and "2 stretches break a limit" in msg and "t = 34.95" in msg


def test_clothoid_corners_deviate_by_the_classic_shift():
    r = Route(points=((0, 0), (4, 0), (4, 3)), radius=(1.0,), speed=0.1, accel=0.01)
    traj, rep = shape(r, 100.0, P, T)
    assert rep.applied and rep.steps == ("clothoid corners",) and rep.feasible
    assert check_feasible(traj, 100.0, P, T)[0]
    # Sharpness f a_max / V^2, clothoid length L = 1 / (R c); the arc moves
    # inward by p = L^2 / (24 R) - L^4 / (2688 R^3), the turn's middle by
    # p / cos(45 deg) (the largest deviation).
    c = SHAPING_FRACTION * A_MAX / 0.1 ** 2
    ell = 1.0 / c
    p = ell ** 2 / 24 - ell ** 4 / 2688
    assert rep.max_deviation == pytest.approx(p / math.cos(math.pi / 4), rel=0.01)
    # Same speed everywhere: the time changes by the change of length over V.
    assert rep.time_added == pytest.approx((traj.length - r.length) / 0.1, abs=1e-9)
    # The yaw acceleration of the ramps: c V^2 = f a_max.
    tab = traj.table(np.arange(0, 100, 0.01))
    assert np.abs(np.gradient(tab[:, RR], 0.01)).max() == pytest.approx(
        SHAPING_FRACTION * A_MAX, rel=0.02)


def test_time_warp_is_exact():
    base = Circle(radius=1.0, omega=0.1)
    half = TimeWarped(base, (0.5,) * 11, 1.0)  # constant sigma: base(t / 2)
    t = np.linspace(0, 18, 7)
    a, b = base.table(t / 2), half.table(t)
    assert_allclose(b[:, XR], a[:, XR], atol=1e-14)
    assert_allclose(b[:, VXR], a[:, VXR] / 2, atol=1e-14)
    assert_allclose(b[:, AXR], a[:, AXR] / 4, atol=1e-14)
    # sigma from 1 to 0.5 over tau in [0, 1]: t(1) = ln(0.5 / 1) / (-0.5) = 2 ln 2.
    ramp = TimeWarped(base, (1.0, 0.5), 1.0)
    assert ramp.time_of(1.0) == pytest.approx(2 * math.log(2), rel=1e-14)
    tau, s, g = ramp.clock(np.array([2 * math.log(2), math.log(4 / 3) / 0.5]))
    assert_allclose([tau, s], [[1.0, 0.5], [0.5, 0.75]], rtol=1e-14)  # sigma = e^{-t/2}
    assert g[1] == -0.5
    # Velocity and acceleration are the derivatives of position.
    t = np.linspace(0.0, 1.3, 130001)
    tab = ramp.table(t)
    dt = t[1] - t[0]
    assert_allclose(tab[1:-1, VXR], np.gradient(tab[:, XR], dt)[1:-1], atol=1e-9)
    assert_allclose(tab[1:-1, AXR], np.gradient(tab[:, VXR], dt)[1:-1], atol=1e-7)


def test_too_fast_circle_is_slowed_where_it_turns_too_fast():
    fast = Circle(radius=0.5, omega=0.8)  # 0.8 rad/s, above 0.8 x 0.458
    traj, rep = shape(fast, 100.0, P, T)
    assert rep.steps == ("local time-scaling",) and rep.feasible
    assert check_feasible(traj, 100.0, P, T)[0]
    tab = traj.table(np.arange(0, 100, 0.05))
    assert_allclose(np.hypot(tab[:, XR], tab[:, YR]), 0.5, atol=1e-12)  # same geometry
    assert rep.max_deviation == 0.0
    assert np.abs(tab[:, RR]).max() <= R_MAX


def test_lawnmower_is_slowed_locally_not_uniformly():
    lm = Lawnmower(width=6, height=2, spacing=1, turn_radius=0.4, speed=0.1, accel=0.01)
    traj, rep = shape(lm, 300.0, P, T)
    assert rep.feasible and check_feasible(traj, 300.0, P, T)[0]
    speed = np.hypot(*traj.table(np.arange(0, traj.end_time, 0.05))[:, [VXR, VYR]].T)
    # Two tight U-turns (1 m apart) slow it; the 6 m legs keep the planned speed
    # (a uniform slow-down would fly none of it at 0.1 m/s).
    assert np.mean(np.abs(speed - 0.1) < 1e-9) > 0.4
    assert 0 < rep.time_added < 0.35 * lm.end_time
    assert 0 < rep.max_deviation < 0.1


def test_simulate_reports_shaping_and_it_can_be_turned_off():
    sc = load_scenario("paper-straight", ["simulation.duration=60"])
    route = Route(points=((-1, -2), (0, -2), (0, 0)), radius=(0.4,), speed=0.1, accel=0.01)
    sc = dataclasses.replace(sc, trajectory=route)
    res = simulate(sc, record_every=0, progress=None)
    assert res.shaping.applied and res.metrics["shaping_max_deviation"] > 0
    assert res.summary()["shaping"].startswith("shaped (clothoid corners")
    off = load_scenario("paper-straight", ["simulation.duration=60", "simulation.shaping=false"])
    off = dataclasses.replace(off, trajectory=route)
    assert not planned_trajectory(off)[1].applied
    assert_allclose(reference_for(off), route.table(np.arange(3000) * 0.02))
    assert not np.allclose(reference_for(sc)[:, AXR], reference_for(off)[:, AXR])


def test_station_keeping_is_feasible_as_it_is():
    st = StationKeeping(points=((-2, 0), (0, 0)), dwell=(0, 120))
    assert shape(st, 150.0, P, T)[0] is st
