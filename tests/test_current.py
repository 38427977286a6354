"""ADRC+'s current observer: the heading target through the water, its rate, the estimate."""

import dataclasses
import math

import numpy as np
import pytest

from bsrtrack import ADRCController, load_scenario, simulate, simulate_batch
from bsrtrack.controller import ADRCPlusConfig
from bsrtrack.errors import ConfigError
from bsrtrack.experiments import protocol as P
from bsrtrack.kernels import tracking as K
from bsrtrack.kernels.guidance import YAW_LOS, current_observe, water_course_rate, yaw_reference
from bsrtrack.kernels.reference import N_REF
from bsrtrack.trajectories import Circle


def _row(x, y, vx, vy, ax=0.0, ay=0.0):
    ref = np.zeros((1, N_REF))
    ref[0, :6] = x, y, vx, vy, ax, ay
    return ref


def test_los_target_through_the_water_by_hand():
    # On the reference, moving east at 0.1 m/s in a 3 cm/s current from the
    # south (flowing north): the water velocity must be (0.1, -0.03), so the
    # robot heads atan(0.3) = 0.2915 rad to the right of the path.
    ref = _row(1.0, 2.0, 0.1, 0.0)
    psi = yaw_reference(YAW_LOS, 0.1, 1.0, 2.0, ref, 0, 0.0, 0.03)
    assert psi == pytest.approx(-math.atan(0.3), abs=1e-15)
    # 0.5 m south of the reference (kb = 0.1 1/s): W = (0.1, 0.05 - 0.03).
    psi = yaw_reference(YAW_LOS, 0.1, 1.0, 1.5, ref, 0, 0.0, 0.03)
    assert psi == pytest.approx(math.atan2(0.02, 0.1), abs=1e-15)
    # Without a current estimate: the paper-free LOS blend as before.
    assert yaw_reference(YAW_LOS, 0.1, 1.0, 1.5, ref, 0) == pytest.approx(math.atan2(0.05, 0.1))


def test_controller_steers_the_water_course():
    # The whole step: ADRC+ on the reference with a current estimate set by
    # hand (sideslip off, innovation filter so slow that the estimate keeps
    # its value) asks for heading atan2(vyr - cy, vxr - cx).
    cfg = ADRCPlusConfig(sideslip=False, current_filter=1e9)
    ctrl = ADRCController(cfg, period=0.02)
    ref = (0.0, 0.0, 0.08, 0.06, 0.0, 0.0)
    ctrl.reset((0.0, 0.0, 0.0), ref)
    ctrl.state[K.S_CUR_X], ctrl.state[K.S_CUR_Y] = -0.02, 0.01
    ctrl.step(0.0, (0.0, 0.0, 0.0), ref)
    from bsrtrack.kernels.outputs import O_PSI_D
    assert ctrl.output[O_PSI_D] == pytest.approx(math.atan2(0.06 - 0.01, 0.08 + 0.02), abs=1e-9)


def _circle_rate_by_hand(theta, c, radius=1.0, omega=0.1):
    # v_r = R w (-sin, cos), a_r = -R w^2 (cos, sin); W = v_r - (c, 0).
    wx, wy = -radius * omega * math.sin(theta) - c, radius * omega * math.cos(theta)
    ax, ay = -radius * omega ** 2 * math.cos(theta), -radius * omega ** 2 * math.sin(theta)
    return (wx * ay - wy * ax) / (wx * wx + wy * wy)


def test_water_course_rate_by_hand_on_the_circle():
    traj = Circle(radius=1.0, omega=0.1)
    t = np.array([0.0, 5 * math.pi])  # theta = 0 and pi/2
    ref = traj.table(t)
    # No current: the path heading rate omega.
    assert water_course_rate(ref, 0, 0.0, 0.0, 0.0, 0.0) == pytest.approx(0.1, rel=1e-12)
    # A 3 cm/s current along +x: at theta = 0, R^2 w^3 / (c^2 + R^2 w^2) = 0.001 / 0.0109;
    # at theta = pi/2 (moving against it), R w^2 / (R w + c) = 0.01 / 0.13.
    assert water_course_rate(ref, 0, 0.03, 0.0, 0.0, 0.0) == pytest.approx(0.001 / 0.0109,
                                                                           rel=1e-12)
    assert water_course_rate(ref, 1, 0.03, 0.0, 0.0, 0.0) == pytest.approx(0.01 / 0.13, rel=1e-9)
    assert _circle_rate_by_hand(math.pi / 2, 0.03) == pytest.approx(0.01 / 0.13, rel=1e-12)


def test_water_course_rate_against_a_finite_difference():
    traj = Circle(radius=0.5, omega=0.2)
    dt = 1e-5
    rng = np.random.default_rng(3)
    for t in rng.uniform(0.0, 60.0, 8):
        c0 = rng.uniform(-0.03, 0.03, 2)
        dc = rng.uniform(-1e-3, 1e-3, 2)  # a slowly turning estimate [m/s^2]
        ref = traj.table(np.array([t - dt, t, t + dt]))
        course = [math.atan2(ref[i, 3] - c0[1] - (i - 1) * dt * dc[1],
                             ref[i, 2] - c0[0] - (i - 1) * dt * dc[0]) for i in range(3)]
        fd = (course[2] - course[0]) / (2 * dt)
        assert water_course_rate(ref, 1, c0[0], c0[1], dc[0], dc[1]) == pytest.approx(fd,
                                                                                      rel=1e-6)


def test_water_course_rate_is_bounded_at_rest():
    # At the end of a path (v_r = 0) with no current, W = 0: a finite rate, not a NaN.
    ref = _row(0.0, 0.0, 0.0, 0.0)
    assert water_course_rate(ref, 0, 0.0, 0.0, 0.0, 0.0) == 0.0
    assert water_course_rate(ref, 0, 1e-4, 0.0, 0.0, 1e-4) == pytest.approx(1e-8 / 0.003 ** 2)


def test_observer_converges_to_a_constant_current_kinematically():
    # A robot turning at 0.1 rad/s at 0.1 m/s through the water with the
    # quasi-steady sway -(m11/d22) u r, carried by a current (0.02, -0.015):
    # the ground velocity the ESOs would see.  The estimate converges to it.
    h, gain, sway_time, r, u = 0.02, 0.1, 0.5, 0.1, 0.1
    true = np.array([0.02, -0.015])
    cx = cy = ef = 0.0
    for k in range(int(200 / h)):
        psi = r * k * h
        c, s = math.cos(psi), math.sin(psi)
        v = -sway_time * u * r
        vx, vy = c * u - s * v + true[0], s * u + c * v + true[1]
        cx, cy, ef = current_observe(cx, cy, ef, vx, vy, psi, r, gain, 0.1, sway_time, 1.0, h)
    assert np.hypot(cx - true[0], cy - true[1]) < 1e-4
    # The bound holds: a 0.2 m/s current is estimated at |c| = c_max.
    cx = cy = ef = 0.0
    for k in range(int(100 / h)):
        psi = r * k * h
        vx, vy = 0.1 * math.cos(psi) + 0.2, 0.1 * math.sin(psi)
        cx, cy, ef = current_observe(cx, cy, ef, vx, vy, psi, 0.0, 1.0, 0.05, 0.0, 0.0, h)
    assert math.hypot(cx, cy) == pytest.approx(0.05, rel=1e-12)


class _Recording(ADRCController):
    """ADRCController that keeps its current estimate after each step."""

    def step(self, t, pose, reference):
        out = super().step(t, pose, reference)
        self.estimate = (self.state[K.S_CUR_X], self.state[K.S_CUR_Y])
        return out


@pytest.mark.parametrize("current", [(0.02, -0.01), (0.0, 0.0)])
def test_observer_finds_the_current_in_closed_loop(current):
    # The R = 1 m circle, Table I plant and disturbances, from the paper's pose.
    sc = load_scenario("adrc-plus-circle",
                       [f"disturbance.current.velocity=[{current[0]}, {current[1]}]"])
    ctrl = _Recording(sc.controller, sc.thrusters, sc.simulation.period)
    res = simulate(sc, controller=ctrl, record_every=0, progress=False)
    assert res.status == "tracking"
    assert math.hypot(ctrl.estimate[0] - current[0], ctrl.estimate[1] - current[1]) < 0.002


def test_current_options_are_checked():
    with pytest.raises(ConfigError, match="current_max"):
        load_scenario("adrc-plus-circle", ["controller.current_max=0"])
    with pytest.raises(ConfigError, match="current_gain"):
        ADRCPlusConfig(current_gain=-0.1)
    with pytest.raises(ConfigError, match="sway_time"):
        ADRCPlusConfig(sway_time=float("nan"))
    assert ADRCPlusConfig().current_gain > 0 and P.controllers()["adrc-plus"].current_gain > 0


def _cell(path, condition, n, **change):
    ctrl = dataclasses.replace(P.controllers()["adrc-plus"], **change)
    traj = (P.DESIGN | P.HELD_OUT)[path]
    sc = P.base_scenario(path, traj, condition, ctrl)
    idx = np.arange(n)
    b = simulate_batch(sc, idx, P.cell_overrides(sc, path, condition, P.draws(n), idx),
                       progress=False)
    return P.batch_distribution(b)


def _check_current_targets(n):
    circle = _cell("circle", "current", n)
    assert circle["median"] <= 0.010, circle  # the target (was 42 mm)
    assert circle["lost"] == 0.0
    spline = _cell("spline-a", "current", n)  # held out: station keeping at its end
    # Was 13-25% lost when "lost" meant a final-window mean above 0.15 m; that is what this
    # guards (the stricter final-window maximum of `status.is_lost` counts 1 of 50 here).
    assert spline["max"] <= P.LOST and spline["diverged"] == 0.0, spline
    # Holding a point facing upstream, the observer sees only the current's normal
    # component: the along-heading part must have converged while the path moved.
    # The design paths never stop, so the tuning cannot see this: the shipped gain
    # (0.043 1/s) leaves spline-a at 20 mm median, the hand-set 0.1 1/s at 1 mm.
    hand = _cell("spline-a", "current", n, current_gain=ADRCPlusConfig().current_gain)
    assert hand["median"] <= 0.010, hand


def test_protocol_current_targets_on_50_draws():
    _check_current_targets(50)


@pytest.mark.slow
def test_protocol_current_targets_on_1000_draws():
    _check_current_targets(1000)
