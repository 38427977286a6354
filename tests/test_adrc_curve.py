"""ADRC+ on curved paths: the yaw braking curve and the yaw acceleration feed-forward.

Hand-derived values for both formulas (`bsrtrack.kernels.tracking._yaw_control`
and `_path_yaw_accel`), their validation, and the loss check on the paths
where ADRC+ without them lost draws under random mismatch.
"""

import dataclasses
import math

import numpy as np
import pytest

from bsrtrack import ADRCController, load_scenario, simulate, simulate_batch
from bsrtrack.controller import ADRCPlusConfig, ChannelGains
from bsrtrack.errors import ConfigError
from bsrtrack.experiments import protocol as P
from bsrtrack.thrusters import ThrusterParams
from bsrtrack.trajectories import FigureEight

# Default ADRC+ yaw gains kp = 0.25, kd = 1.0, b0 = 0.25; default thrusters:
# c = 1 N, a = 0.0275 m, so the yaw authority is b0 * 4 c a = 0.0275 rad/s^2.
KP, KD, B0, AUTHORITY = 0.25, 1.0, 0.25, 0.25 * 4 * 1.0 * 0.0275


def _demanded_yaw(cfg, psi, rr, rr_reset=None):
    """Yaw moment demanded at the first step from pose (0, 0, psi) [N m].

    The reference is 1 cm ahead along +x at 0.1 m/s with path heading 0 and
    heading rate ``rr`` (``rr_reset`` at the reset): the LOS target is
    atan2(0, 0.1 + kb 0.01) = 0.  At the first step the ESOs still hold the
    measurement with zero rate and disturbance (z1 = psi, z2 = z3 = 0).
    """
    ctrl = ADRCController(cfg, ThrusterParams(), period=0.02)
    row = lambda r: (0.01, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0, r)  # noqa: E731
    ctrl.reset((0.0, 0.0, psi), row(rr if rr_reset is None else rr_reset))
    ctrl.step(0.0, (0.0, 0.0, psi), row(rr))
    assert ctrl.state[12:15].tolist() == [psi, 0.0, 0.0]  # yaw ESO untouched
    return ctrl.demanded_wrench[1]


def _cfg(**kw):
    return ADRCPlusConfig(sideslip=False, yaw_accel_feedforward=False, **kw)


def test_braking_curve_caps_the_closing_rate_far_from_the_target():
    # e = -1.2 rad: linear closing rate kp/kd |e| = 0.3 rad/s; braking curve with
    # beta = 0.2: sqrt(2 * 0.2 * 0.0275 * 1.2) = sqrt(0.0132) = 0.114891 rad/s.
    w = math.sqrt(0.0132)
    assert _demanded_yaw(_cfg(yaw_brake=0.2), 1.2, 0.0) == pytest.approx(-KD * w / B0, rel=1e-12)
    # Without it: the linear PD, kp e / b0 = -1.2 N m.
    assert _demanded_yaw(_cfg(yaw_brake=0.0), 1.2, 0.0) == pytest.approx(-1.2, rel=1e-12)


def test_braking_curve_counts_the_target_turning_away_not_toward():
    w = math.sqrt(0.0132)
    # Target turning away (rr = -0.05 rad/s, e < 0): close 0.114891 rad/s faster
    # than it turns, u0 = kd (-0.05 - w).
    away = _demanded_yaw(_cfg(yaw_brake=0.2), 1.2, -0.05)
    assert away == pytest.approx(KD * (-0.05 - w) / B0, rel=1e-12)
    # Target turning toward the heading (rr = +0.05): the heading's own rate is
    # capped by the curve, u0 = kd (0.05 - (w + 0.05)) = -kd w.
    toward = _demanded_yaw(_cfg(yaw_brake=0.2), 1.2, 0.05)
    assert toward == pytest.approx(-KD * w / B0, rel=1e-12)


def test_braking_curve_is_the_linear_pd_near_the_target():
    # e = -0.01: kp/kd |e| = 0.0025 < sqrt(2 * 0.0055 * 0.01) = 0.0105, so
    # u0 = kp e + kd rr exactly as without the curve.
    for rr in (0.0, 0.03, -0.03):
        on = _demanded_yaw(_cfg(yaw_brake=0.2), 0.01, rr)
        off = _demanded_yaw(_cfg(yaw_brake=0.0), 0.01, rr)
        assert on == pytest.approx(off, rel=1e-12)
        assert on == pytest.approx((KP * -0.01 + KD * rr) / B0, rel=1e-12)


def test_yaw_acceleration_feedforward_is_the_difference_of_the_heading_rate():
    # rr goes 0 -> 1e-4 rad/s in one 0.02 s period: 0.005 rad/s^2, i.e. 0.02 N m
    # more yaw demand at b0 = 0.25.
    on = _demanded_yaw(ADRCPlusConfig(sideslip=False, yaw_brake=0.0), 0.0, 1e-4, rr_reset=0.0)
    off = _demanded_yaw(_cfg(yaw_brake=0.0), 0.0, 1e-4, rr_reset=0.0)
    assert on - off == pytest.approx(0.005 / B0, rel=1e-9)
    # A jump of 0.1 rad/s (5 rad/s^2) is clipped to the authority, 0.0275 rad/s^2.
    on = _demanded_yaw(ADRCPlusConfig(sideslip=False, yaw_brake=0.0), 0.0, 0.1, rr_reset=0.0)
    off = _demanded_yaw(_cfg(yaw_brake=0.0), 0.0, 0.1, rr_reset=0.0)
    assert on - off == pytest.approx(AUTHORITY / B0, rel=1e-9)


def test_sideslip_rate_feedforward_adds_sway_time_times_the_heading_acceleration():
    # The sideslip compensation steers heading = course + sway_time r, so the rate
    # reference gains sway_time rr'.  rr goes 0 -> 1e-4 rad/s in one 0.02 s period
    # (rr' = 0.005 rad/s^2); at the first step the ESO velocities are zero, so the
    # slip itself is not yet applied and only the rate term differs:
    # kd * sway_time * 0.005 / b0 = 0.01 N m with sway_time = 0.5 s.
    base = dict(sideslip=True, yaw_accel_feedforward=False, yaw_brake=0.0)
    off = _demanded_yaw(ADRCPlusConfig(**base, slip_rate_feedforward=False), 0.0, 1e-4,
                        rr_reset=0.0)
    for tau in (0.5, 2.0):
        on = _demanded_yaw(ADRCPlusConfig(**base, sway_time=tau), 0.0, 1e-4, rr_reset=0.0)
        assert on - off == pytest.approx(KD * tau * 0.005 / B0, rel=1e-9)
    # A jump of 0.1 rad/s in one period (5 rad/s^2) counts as the authority,
    # 0.0275 rad/s^2, as for the acceleration feed-forward.
    jump = _demanded_yaw(ADRCPlusConfig(**base), 0.0, 0.1, rr_reset=0.0) - _demanded_yaw(
        ADRCPlusConfig(**base, slip_rate_feedforward=False), 0.0, 0.1, rr_reset=0.0)
    assert jump == pytest.approx(KD * 0.5 * AUTHORITY / B0, rel=1e-9)
    # Without the sideslip compensation there is no slip to follow: no term.
    plain = dict(base, sideslip=False)
    assert _demanded_yaw(ADRCPlusConfig(**plain), 0.0, 1e-4, rr_reset=0.0) == pytest.approx(
        _demanded_yaw(ADRCPlusConfig(**plain, slip_rate_feedforward=False), 0.0, 1e-4,
                      rr_reset=0.0), rel=1e-12)


def test_sideslip_rate_feedforward_removes_the_yaw_lag_on_a_held_out_sinusoid():
    # Nominal plant, drawn start poses: without the term the cross-track error
    # follows the PD's lag of the slip's rate.  20 draws, the hand-set gains:
    # median 8.6 mm without, 2.1 mm with.
    def median(on):
        ctrl = dataclasses.replace(P.controllers(tuned=False)["adrc-plus"],
                                   slip_rate_feedforward=on)
        traj = P.HELD_OUT["sinusoid-0.5"]
        sc = P.base_scenario("sinusoid-0.5", traj, "nominal", ctrl)
        d, idx = P.draws(20), np.arange(20)
        b = simulate_batch(sc, idx, P.cell_overrides(sc, "sinusoid-0.5", "nominal", d, idx),
                           progress=None)
        return P.batch_distribution(b)["median"]
    assert median(True) < 0.5 * median(False)


def test_sideslip_filter_blends_the_quasi_steady_slip_with_the_measured_one():
    from bsrtrack.kernels import tracking as T
    from bsrtrack.kernels.reference import N_REF, RR, VXR
    # Robot on the reference, path along +x at 0.1 m/s turning at rr = 0.1 rad/s:
    # the LOS course is 0.  ESO velocities (0.1, 0.01) m/s at heading 0: measured
    # slip atan2(0.01, 0.1) = 0.0996687 rad; quasi-steady slip -0.5 * 0.1 = -0.05 rad.
    ref = np.zeros((1, N_REF))
    ref[0, VXR], ref[0, RR] = 0.1, 0.1

    def targets(slip_filter, steps):
        cp = ADRCPlusConfig(slip_filter=slip_filter, current_gain=0.0).as_array(0.02)
        st = np.zeros(T.N_ADRC_STATE)
        st[T.SX + T.Z2], st[T.SY + T.Z2] = 0.1, 0.01
        return [T._yaw_target(st, cp, 0.0, 0.0, ref, 0) for _ in range(steps)]

    meas, model = math.atan2(0.01, 0.1), -0.05
    assert targets(0.0, 1)[0] == pytest.approx(-meas, abs=1e-15)  # measured slip as it is
    # T = 1 s, h = 0.02 s: after one step the correction is h/(T+h) (meas - model)
    # = 0.0029347 rad, so the slip is -0.0470653 rad and the target +0.0470653.
    first = targets(1.0, 1)[0]
    corr = 0.02 / 1.02 * (meas - model)
    assert first == pytest.approx(-(model + corr), rel=1e-12)
    assert first == pytest.approx(0.0470653, abs=1e-7)
    # Held long enough (20 time constants) the correction reaches the measured slip.
    assert targets(1.0, 1000)[-1] == pytest.approx(-meas, abs=1e-8)


def test_station_keeping_holds_the_path_heading_near_a_reference_at_rest():
    from bsrtrack.kernels import tracking as T
    from bsrtrack.kernels.reference import N_REF, PSIR, XR
    # Reference at rest at (0.01, 0) with last heading 2.0 rad.  Robot at (0, 0):
    # 1 cm away.  Hold radius 1.5 cm: the target is 2.0; without it, the LOS
    # course atan2(kb * 0, kb * 0.01) = 0.
    ref = np.zeros((1, N_REF))
    ref[0, XR], ref[0, PSIR] = 0.01, 2.0

    def target(radius, current=(0.0, 0.0)):
        # No sideslip compensation: with a current estimate the zero ESO velocity
        # would be a slip through the water.
        cp = ADRCPlusConfig(hold_radius=radius, sideslip=False).as_array(0.02)
        st = np.zeros(T.N_ADRC_STATE)
        st[T.S_CUR_X], st[T.S_CUR_Y] = current
        return T._yaw_target(st, cp, 0.0, 0.0, ref, 0)

    assert target(0.015) == 2.0
    assert target(0.0) == 0.0
    assert target(0.009) == 0.0  # 1 cm is outside 9 mm
    # A 3 cm/s current estimate along +y: |kb e - v_c| = |(0.1 * 0.01, -0.03)| >
    # 0.1 * 0.015, so the course through the water holds: atan2(-0.03, 0.001).
    kb = ADRCPlusConfig().los_gain
    assert target(0.015, (0.0, 0.03)) == pytest.approx(math.atan2(-0.03, kb * 0.01), rel=1e-12)


def test_validation():
    with pytest.raises(ConfigError, match="yaw_brake must be a share"):
        ADRCPlusConfig(yaw_brake=1.5)
    with pytest.raises(ConfigError, match="yaw_brake must be a finite number >= 0"):
        ADRCPlusConfig(yaw_brake=-0.1)
    with pytest.raises(ConfigError, match='needs yaw.feedback = "pd"'):
        ADRCPlusConfig(yaw=ChannelGains(feedback="fal", b0=0.25))
    ADRCPlusConfig(yaw=ChannelGains(feedback="fal", b0=0.25), yaw_brake=0.0)  # fine
    with pytest.raises(ConfigError, match="yaw_brake"):
        load_scenario("adrc-plus-circle", ["controller.yaw_brake=2"])
    with pytest.raises(ConfigError, match="slip_filter must be a finite number >= 0"):
        ADRCPlusConfig(slip_filter=-1.0)
    with pytest.raises(ConfigError, match="hold_radius must be a finite number >= 0"):
        ADRCPlusConfig(hold_radius=-0.01)


def _figure_eight():
    sc = load_scenario("adrc-plus-circle", ["simulation.duration=40"])
    return dataclasses.replace(sc, trajectory=FigureEight(size=1.0, omega=0.05))


def test_python_driven_adrc_plus_equals_compiled_on_a_figure_eight():
    sc = _figure_eight()
    compiled = simulate(sc, seed=3)
    python = simulate(sc, seed=3, controller=ADRCController(sc.controller, sc.thrusters,
                                                            sc.simulation.period))
    np.testing.assert_array_equal(python.trace, compiled.trace)


def test_kernels_match_plain_python_on_a_figure_eight():
    import baseline  # bench/baseline.py (pytest's pythonpath)
    sc = _figure_eight()
    res = simulate(sc, seed=4)
    states = np.array(baseline.simulate(sc, seed=4))
    assert np.max(np.abs(states - res.trace[:, 1:7])) < 1e-9
    # The braking curve and the feed-forward were both active on this run.
    assert np.any(np.abs(res["tau_r_dem"]) > 0.11)


def test_station_keeping_rule_on_a_closed_loop_run():
    from bsrtrack.trajectories import Waypoints
    sc = load_scenario("adrc-plus-circle", ["simulation.duration=60", "initial.pose=[0, 0, 0]",
                                            "controller.current_gain=0"])
    sc = dataclasses.replace(sc, trajectory=Waypoints(points=((0.0, 0.0), (0.4, 0.3)),
                                                      speed=0.1, accel=0.01))
    res = simulate(sc, seed=5)
    # Table I's random forces keep the robot wandering about the end point.  At each
    # step the target is the last heading exactly when the reference is at rest and
    # the measured robot (perfect camera) is within the hold radius of it.
    rest = np.hypot(res["vxr"], res["vyr"]) < 0.01
    near = np.hypot(res["xr"] - res["x"], res["yr"] - res["y"]) < sc.controller.hold_radius
    held = np.abs(np.angle(np.exp(1j * (res["psi_d"] - res["psi_r"])))) < 1e-12
    assert (rest & near).sum() > 100  # the hold was exercised
    np.testing.assert_array_equal(held[rest], near[rest])


def _lost(path, n, **kw):
    ctrl = dataclasses.replace(P.controllers(tuned=False)["adrc-plus"], **kw)
    traj = {**P.DESIGN, **P.HELD_OUT}[path]
    sc = P.base_scenario(path, traj, "mismatch", ctrl)
    d, idx = P.draws(n), np.arange(n)
    b = simulate_batch(sc, idx, P.cell_overrides(sc, path, "mismatch", d, idx), progress=None)
    return P.batch_distribution(b)["lost"]


def test_no_loss_on_the_losing_curved_paths_under_mismatch():
    """Hand-set ADRC+ gains: without the two options 8 of the first 100 sinusoid-0.3
    mismatch draws are lost (21% of 300 with the previous tuned gains), none with them."""
    assert _lost("sinusoid-0.3", 100) == 0.0
    assert _lost("sinusoid-0.3", 100, yaw_brake=0.0, yaw_accel_feedforward=False) > 0.05


@pytest.mark.slow
@pytest.mark.parametrize("path", ["figure-eight-1.5", "sinusoid-0.3", "circle-0.5",
                                  "figure-eight-1.0", "sinusoid-0.2-fast"])
def test_at_most_half_a_percent_lost_over_1000_mismatch_draws(path):
    assert _lost(path, 1000) <= 0.005


def test_braking_curve_is_off_at_a_standstill_reference():
    # Reference at rest 1 cm ahead: the LOS target is the azimuth atan2(0, kb 0.01) = 0;
    # e = -1.2 gives the linear PD's kp e / b0 = -1.2 N m even with the curve on.
    ctrl = ADRCController(_cfg(yaw_brake=0.2), ThrusterParams(), period=0.02)
    row = (0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    ctrl.reset((0.0, 0.0, 1.2), row)
    ctrl.step(0.0, (0.0, 0.0, 1.2), row)
    assert ctrl.demanded_wrench[1] == pytest.approx(KP * -1.2 / B0, rel=1e-12)
