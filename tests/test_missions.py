"""Mission paths: line-arc geometry, surveys, polygons, holds, joined missions
(hand-derived centres, tangent points, lengths and speeds)."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from bsrtrack import ConfigError
from bsrtrack.kernels.reference import AXR, AYR, PSIR, RR, VXR, VYR, XR, YR
from bsrtrack.missions import corner_turn, piece_at
from bsrtrack.scenario import scenario_from_dict
from bsrtrack.trajectories import Lawnmower, Mission, RoundedPolygon, Route, StationKeeping

L_CORNER = Route(points=((0, 0), (4, 0), (4, 3)), radius=(1.0,), speed=0.1, accel=0.01)


def test_route_corner_is_an_arc_tangent_to_both_legs():
    r = L_CORNER
    # A 90 degree corner of radius 1 at (4, 0): the arc leaves the first leg
    # R tan(45 deg) = 1 m before the corner, at (3, 0), centre (3, 1), and
    # joins the second leg at (4, 1); length 3 + pi/2 + 2.
    assert r.length == pytest.approx(5 + math.pi / 2, abs=1e-12)
    s = np.linspace(3.0, 3.0 + math.pi / 2, 50)
    x, y, th, k = r.geometry(s)
    assert_allclose(np.hypot(x - 3, y - 1), 1.0, atol=1e-12)
    assert_allclose(k[:-1], 1.0)  # the last point starts the next leg
    assert_allclose([x[0], y[0], th[0]], [3, 0, 0], atol=1e-12)
    assert_allclose([x[-1], y[-1], th[-1]], [4, 1, math.pi / 2], atol=1e-12)
    # The arc's middle cuts the corner by R (1 / cos(45 deg) - 1).
    xm, ym, _, _ = r.geometry(np.array([3 + math.pi / 4]))
    assert math.hypot(xm[0] - 4, ym[0]) == pytest.approx(math.sqrt(2) - 1, abs=1e-12)
    assert_allclose(r.geometry(np.array([r.length]))[:2], [[4], [3]], atol=1e-12)


def test_route_speed_profile_and_arc_acceleration():
    r = L_CORNER
    # Trapezoid: 10 s to reach 0.1 m/s (0.5 m), cruise, 10 s to stop.
    assert r.end_time == pytest.approx(20 + (r.length - 1.0) / 0.1, abs=1e-12)
    t_mid = 10 + (3 + math.pi / 4 - 0.5) / 0.1  # the middle of the arc, cruising
    row = r.table(np.array([5.0, t_mid, r.end_time + 10]))
    assert row[0, XR] == pytest.approx(0.5 * 0.01 * 25)
    assert math.hypot(row[1, VXR], row[1, VYR]) == pytest.approx(0.1, abs=1e-12)
    # Centripetal: V^2 / R = 0.01 m/s^2 toward the centre (3, 1).
    to_c = np.array([3 - row[1, XR], 1 - row[1, YR]])
    assert_allclose(row[1, [AXR, AYR]], 0.01 * to_c / np.hypot(*to_c), atol=1e-12)
    assert row[1, RR] == pytest.approx(0.1)  # k V
    assert row[1, PSIR] == pytest.approx(math.pi / 4)
    assert_allclose(row[2, [XR, YR, VXR, VYR, RR]], [4, 3, 0, 0, 0], atol=1e-12)
    assert row[2, PSIR] == pytest.approx(math.pi / 2)  # held at the end


def test_lawnmower_and_polygon_lengths():
    # 4 legs of 4 m, 1 m apart, semicircle U-turns (R = 0.5): straights
    # 3.5 + 3 + 3 + 3.5, six quarter arcs of 0.5 m radius.
    lm = Lawnmower(width=4, height=3, spacing=1, turn_radius=0.5)
    assert lm.length == pytest.approx(13 + 1.5 * math.pi, abs=1e-12)
    x, y, th, _ = lm.geometry(np.array([lm.length]))
    assert_allclose([x[0], y[0], th[0] % (2 * math.pi)], [0, 3, math.pi], atol=1e-12)
    # R = 0.4: a 0.2 m straight between the quarter arcs of each U-turn.
    lm4 = Lawnmower(width=4, height=3, spacing=1, turn_radius=0.4)
    assert lm4.length == pytest.approx(4 * 4 + 3 * 1 - 6 * 2 * 0.4 + 6 * 0.4 * math.pi / 2)
    sq = RoundedPolygon(vertices=((0, 0), (3, 0), (3, 3), (0, 3)), radius=(0.5,), laps=2)
    assert sq.length == pytest.approx(2 * (4 * 2 + math.pi * 0.5 * 2 / 2 * 2), abs=1e-12)
    x, y, _, _ = sq.geometry(np.array([0.0, sq.length]))
    assert_allclose([x, y], [[1.5, 1.5], [0, 0]], atol=1e-12)  # from and back to the middle


def test_station_keeping_holds_with_the_arrival_heading():
    st = StationKeeping(points=((-2, 0), (0, 1e-12 * 0)), dwell=(5.0, 100.0))
    # Transit of 2 m at 0.1 m/s, 0.01 m/s^2: 10 s up, 10 s cruise, 10 s down.
    assert st.end_time == pytest.approx(5 + 30 + 100)
    tab = st.table(np.array([0.0, 5.0 + 15.0, 40.0, 200.0]))
    assert_allclose(tab[0, [XR, YR, VXR]], [-2, 0, 0], atol=1e-12)
    assert tab[1, XR] == pytest.approx(-1.0)  # half way at half time
    assert_allclose(tab[2:, [XR, YR, VXR, VYR, RR, PSIR]], 0.0, atol=1e-12)
    one = StationKeeping(points=((1, 2),), dwell=(50,), heading=0.3)
    assert_allclose(one.table(np.array([10.0]))[0, [XR, YR, PSIR]], [1, 2, 0.3])


def test_mission_joins_parts_with_a_transit():
    m = Mission((L_CORNER, StationKeeping(points=((6, 3),), dwell=(20,))))
    # (4, 3) -> (6, 3): a 2 m transit (30 s, as above), then the hold.
    assert m.end_time == pytest.approx(L_CORNER.end_time + 30 + 20)
    tab = m.table(np.array([L_CORNER.end_time, L_CORNER.end_time + 15, m.end_time + 1]))
    assert_allclose(tab[:, [XR, YR]], [[4, 3], [5, 3], [6, 3]], atol=1e-9)


@pytest.mark.parametrize("traj", [
    L_CORNER, Lawnmower(turn_radius=0.4), RoundedPolygon(laps=2),
    Mission((Lawnmower(), StationKeeping(points=((0, 0),), dwell=(10,)))),
    L_CORNER.clothoid_corners(lambda v: 2.0)], ids=["route", "lawnmower", "polygon",
                                                    "mission", "clothoid"])
def test_velocity_and_acceleration_are_derivatives(traj):
    t = np.linspace(0.0, 300.0, 300001)
    tab = traj.table(t)
    dt = t[1] - t[0]
    inner = slice(1, -1)
    # Central differences are exact to O(dt^2); within dt of a kink of the speed
    # profile or of the curvature (the acceleration jumps by up to V^2 / R = 0.025
    # m/s^2) they are off by up to that jump times dt / 4.
    assert_allclose(tab[inner, VXR], np.gradient(tab[:, XR], dt)[inner], atol=8e-6)
    assert_allclose(tab[inner, VYR], np.gradient(tab[:, YR], dt)[inner], atol=8e-6)
    # Acceleration jumps where the profile or curvature does: compare away from them.
    ax = np.gradient(tab[:, VXR], dt)
    ok = np.abs(np.gradient(ax, dt)) < 1.0
    assert ok.mean() > 0.99
    assert_allclose(tab[ok, AXR], ax[ok], atol=5e-6)  # of accelerations up to 0.025


def test_clothoid_piece_against_integration():
    piece = (1.0, 2.0, 0.3, 0.5, -1.7, 1.2)  # x0, y0, th0, k0, c, length
    s = np.linspace(0.0, 1.2, 120001)
    th = 0.3 + 0.5 * s - 0.85 * s * s
    x = 1.0 + np.concatenate([[0], np.cumsum(0.5 * (np.cos(th[1:]) + np.cos(th[:-1])) * 1e-5)])
    y = 2.0 + np.concatenate([[0], np.cumsum(0.5 * (np.sin(th[1:]) + np.sin(th[:-1])) * 1e-5)])
    px, py, pth, pk = piece_at(piece, s)
    assert_allclose(px, x, atol=1e-9)
    assert_allclose(py, y, atol=1e-9)
    assert_allclose(pk, 0.5 - 1.7 * s)


def test_clothoid_corner_keeps_the_legs_and_turn():
    c = 2.0
    specs, tan = corner_turn(math.pi / 2, 1.0, c)
    # Curvature ramps 0 -> 1 over 1/(R c) = 0.5 m, each ramp turning 1/(2 R^2 c) = 0.25 rad.
    assert specs[0] == (0.0, c, 0.5) and specs[2] == (1.0, -c, 0.5)
    assert specs[1][2] == pytest.approx(math.pi / 2 - 0.5)
    assert tan > 1.0  # longer than the arc's R tan(45 deg): it starts earlier
    sh = L_CORNER.clothoid_corners(lambda v: c)
    x, y, th, k = sh.geometry(np.linspace(0, sh.length, 20001))
    on_first = th < 1e-15
    assert_allclose(y[on_first], 0.0, atol=1e-12)
    on_second = np.abs(th - math.pi / 2) < 1e-15
    assert_allclose(x[on_second], 4.0, atol=1e-12)
    assert np.abs(np.diff(k)).max() <= c * sh.length / 20000 * 1.0001  # no step
    assert_allclose([x[-1], y[-1]], [4, 3], atol=1e-12)


def test_mission_in_a_scenario_file_round_trips():
    import tomllib
    data = {"trajectory": {"kind": "mission", "parts": [
        {"kind": "lawnmower", "width": 4, "height": 2, "turn_radius": 0.4},
        {"kind": "route", "points": [[0, 2], [0, 4], [2, 4]], "radius": 0.5},
        {"kind": "station", "points": [[2, 4]], "dwell": 30}]}}
    sc = scenario_from_dict(data)
    assert isinstance(sc.trajectory, Mission) and len(sc.trajectory.parts) == 3
    assert scenario_from_dict(tomllib.loads(sc.to_toml())) == sc
    for bad, match in [({"kind": "route", "radius": -1}, "trajectory.radius must be a radius"),
                       ({"kind": "mission", "parts": [{"kind": "circle"}]},
                        r"trajectory.parts\[0\].kind must be one of"),
                       ({"kind": "mission", "parts": [{"kind": "route", "speed": 0}]},
                        r"trajectory.parts\[0\].speed must be a finite number > 0"),
                       ({"kind": "lawnmower", "turn_radius": 0.9}, "at most spacing / 2"),
                       ({"kind": "route", "points": [[0, 0], [1, 0], [1, 1]], "radius": 1.2},
                        "need 1.2 m")]:
        with pytest.raises(ConfigError, match=match):
            scenario_from_dict({"trajectory": bad})
