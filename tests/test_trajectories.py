"""Trajectories: analytic derivatives against finite differences, files, validation."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from bsrtrack import ConfigError, load_scenario, simulate
from bsrtrack.kernels.reference import AXR, AYR, PSIR, RR, VXR, VYR, XR, YR
from bsrtrack.trajectories import Circle, CsvTrajectory, FigureEight, Sinusoid, Straight, Waypoints

KINDS = [Straight(), Circle(), FigureEight(), Sinusoid(),
         Waypoints(points=((0, 0), (2, 0), (2, 2), (0, 3)), speed=0.1, accel=0.05)]


@pytest.mark.parametrize("traj", KINDS, ids=lambda t: type(t).__name__)
def test_velocity_and_acceleration_are_derivatives(traj):
    t = np.linspace(5.0, 40.0, 7001)
    tab = traj.table(t)
    dt = t[1] - t[0]
    vx = np.gradient(tab[:, XR], dt)
    vy = np.gradient(tab[:, YR], dt)
    inner = slice(2, -2)
    assert_allclose(tab[inner, VXR], vx[inner], atol=2e-5)
    assert_allclose(tab[inner, VYR], vy[inner], atol=2e-5)
    assert_allclose(tab[inner, AXR], np.gradient(tab[:, VXR], dt)[inner], atol=5e-4)
    assert_allclose(tab[inner, AYR], np.gradient(tab[:, VYR], dt)[inner], atol=5e-4)
    assert_allclose(tab[:, PSIR], np.arctan2(tab[:, VYR], tab[:, VXR]))
    rate = np.gradient(np.unwrap(tab[:, PSIR]), dt)
    assert_allclose(tab[inner, RR], rate[inner], atol=2e-3)


def test_paper_trajectories_hand_values():
    x, y, vx, vy = Straight()(10.0)
    assert (x, y) == pytest.approx((-2 + 1.5 / 2 ** 0.5, -2 + 1.5 / 2 ** 0.5))
    assert (vx, vy) == pytest.approx((0.15 / 2 ** 0.5, 0.15 / 2 ** 0.5))
    x, y, vx, vy = Circle()(5 * np.pi)  # a quarter turn at 0.1 rad/s
    assert (x, y, vx, vy) == pytest.approx((0.0, 1.0, -0.1, 0.0), abs=1e-12)


def test_waypoints_pass_through_points_at_the_profile_speed():
    wp = Waypoints(points=((0, 0), (3, 0), (3, 3)), speed=0.2, accel=0.05)
    T = 2 * 0.2 / 0.05 + (wp.length - 0.2 ** 2 / 0.05) / 0.2
    tab = wp.table(np.linspace(0, T + 5, 5000))
    speed = np.hypot(tab[:, VXR], tab[:, VYR])
    assert speed.max() == pytest.approx(0.2, rel=1e-3)
    assert_allclose(tab[-1, [XR, YR]], [3, 3], atol=1e-9)  # held at the end
    d = np.hypot(tab[:, XR] - 3, tab[:, YR] - 0).min()
    assert d < 1e-3  # passes through the middle waypoint


def test_csv_trajectory(tmp_path):
    t = np.linspace(0, 60, 61)
    path = tmp_path / "ref.csv"
    path.write_text("t,x,y\n" + "\n".join(f"{a},{0.1 * a},{0.05 * a}" for a in t))
    tr = CsvTrajectory(path=str(path))
    tab = tr.table(np.array([10.0, 70.0]))
    assert_allclose(tab[0, [XR, YR, VXR, VYR]], [1.0, 0.5, 0.1, 0.05], atol=1e-9)
    assert_allclose(tab[1, [XR, YR, VXR, VYR]], [6.0, 3.0, 0.0, 0.0], atol=1e-9)
    # A scenario file names the CSV relative to itself.
    (tmp_path / "mine.toml").write_text('[trajectory]\nkind = "csv"\npath = "ref.csv"\n'
                                        '[simulation]\nduration = 30.0\n')
    res = simulate(load_scenario(tmp_path / "mine.toml"))
    assert res.status in ("tracking", "lost")  # it ran to the end


@pytest.mark.parametrize("text,match", [
    ("a,b\n1,2\n", "header"),
    ("t,x,y\n0,0,0\n", "at least two rows"),
    ("t,x,y\n0,0,0\n0,1,1\n", "increase strictly"),
    ("t,x,y\n0,0,0\n1,zz,1\n", "non-numeric"),
    ("t,x,y\n0,0,0\n1,nan,1\n", "finite"),
])
def test_csv_validation(tmp_path, text, match):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match):
        CsvTrajectory(path=str(path))


def test_missing_csv_and_bad_waypoints():
    with pytest.raises(ConfigError, match="does not exist"):
        CsvTrajectory(path="/no/such.csv")
    with pytest.raises(ConfigError, match="at least two"):
        Waypoints(points=((0, 0),))


def _write_csv(path, t, x, y, psi=None):
    cols = "t,x,y" + (",psi" if psi is not None else "")
    rows = zip(t, x, y, *(() if psi is None else (psi,)), strict=True)
    path.write_text(cols + "\n" + "\n".join(",".join(repr(float(v)) for v in r) for r in rows))
    return CsvTrajectory(path=str(path))


def test_csv_stop_keeps_the_last_moving_heading(tmp_path):
    # West at 0.1 m/s for 20 s, a 30 s stop (the position repeated), then north.
    t = np.arange(0.0, 71.0)
    x = np.where(t < 20, -0.1 * t, -2.0)
    y = np.where(t < 50, 0.0, 0.1 * (t - 50))
    tr = _write_csv(tmp_path / "stop.csv", t, x, y)
    tab = tr.table(np.arange(0.0, 70.0, 0.02))
    hold = (np.arange(0.0, 70.0, 0.02) > 20.0) & (np.arange(0.0, 70.0, 0.02) < 50.0)
    assert_allclose(tab[hold][:, [XR, YR, VXR, VYR, AXR, AYR]],
                    np.tile([-2.0, 0, 0, 0, 0, 0], (hold.sum(), 1)), atol=0)
    assert_allclose(np.abs(tab[hold, PSIR]), np.pi, atol=1e-12)  # still facing west
    moving = np.arange(0.0, 70.0, 0.02) < 19.0
    assert np.all(tab[moving, VXR] < 0) and np.all(np.abs(tab[moving, PSIR]) > 3.1)
    assert tab[-1, PSIR] == pytest.approx(np.pi / 2)  # north after the stop
    # A psi column is the heading, through the stop too.
    tp = _write_csv(tmp_path / "psi.csv", t, x, y, np.full(len(t), 0.3))
    assert_allclose(tp.table(np.array([30.0, 40.0]))[:, PSIR], 0.3)


@pytest.mark.parametrize("radius,omega", [(1.0, 0.1), (0.5, 0.2), (1.0, 0.3), (0.5, 0.8)])
def test_csv_of_a_circle_is_feasible_exactly_when_the_circle_is(tmp_path, radius, omega):
    from bsrtrack.model import BSRParams
    from bsrtrack.thrusters import ThrusterParams
    from bsrtrack.trajectories import check_feasible
    circle = Circle(radius=radius, omega=omega)
    t = np.arange(0.0, 150.0 + 0.25, 0.5)
    tab = circle.table(t)
    tr = _write_csv(tmp_path / "circle.csv", t, tab[:, XR], tab[:, YR])
    P, T = BSRParams(), ThrusterParams()
    assert check_feasible(tr, 150.0, P, T)[0] == check_feasible(circle, 150.0, P, T)[0]
    # The end derivatives come from the samples (not-a-knot), not set to zero:
    # the centripetal acceleration R w^2 at the first and last samples, to the
    # end spline's O((w dt)^2) (dt = 0.5 s).
    ends = tr.table(np.array([0.0, 150.0]))
    assert_allclose(np.hypot(ends[:, AXR], ends[:, AYR]), radius * omega ** 2,
                    rtol=3 * (omega * 0.5) ** 2)
