"""ADRC+ on missions: the governed path parameter, the braking speed gate, the yaw preview."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from bsrtrack import load_scenario, simulate
from bsrtrack.controller import ADRCController, ADRCPlusConfig
from bsrtrack.errors import ConfigError
from bsrtrack.kernels import controllers as KC
from bsrtrack.kernels import outputs as KO
from bsrtrack.kernels import tracking as K
from bsrtrack.kernels.reference import AXR, N_REF, PSIR, RR, VXR, VYR, XR, YR
from bsrtrack.thrusters import ThrusterParams
from bsrtrack.trajectories import Circle, Straight

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import baseline  # noqa: E402

H = 0.02


def _params(**kw):
    return ADRCPlusConfig(**kw).as_array(H)


def _table(traj, n=400):
    return np.ascontiguousarray(traj.table(np.arange(n) * H))


def test_far_robot_makes_the_reference_creep():
    # d = 1 m >= D: g = 0, sigma* = PROGRESS_MIN = 0.2; sigma starts at 1 (reset).
    cp = _params(progress_distance=0.4, progress_heading=0.0, progress_catchup=3.0)
    ref = _table(Straight(start=(0.0, 0.0), heading=0.0, speed=0.1))
    st = np.zeros(KC.N_CTRL_STATE)
    K.adrc_reset(st, cp, 0.0, 1.0, 0.0, ref, 0)
    row = np.zeros((1, ref.shape[1]))
    K.progress_row(st, cp, 0.0, 1.0, 0.0, ref, 10, row)
    new = 1.0 + H / (1.0 + H) * (0.2 - 1.0)
    assert st[K.S_PROG_RATE] == pytest.approx(new, rel=1e-12)
    assert st[K.S_PROG_LAG] == pytest.approx(H * (1.0 - new), rel=1e-12)
    # no lag yet: the row of the clock, velocity times the old rate (1), acceleration
    # 1^2 * 0 + sigma' v with sigma' = (new - 1) / h
    assert row[0, XR] == pytest.approx(ref[10, XR], abs=1e-15)
    assert row[0, VXR] == pytest.approx(0.1, abs=1e-15)
    assert row[0, AXR] == pytest.approx((new - 1.0) / H * 0.1, rel=1e-12)


def test_path_parameter_ramps_and_catches_up():
    # lag 1 s (50 rows), robot 0.3 m from the reference point with D = 0.4: ramp 2 - 1.5 = 0.5;
    # heading error 0.75 E: ramp 0.5; catch-up min(1 + 1/4, 1.5) = 1.25;
    # sigma* = 0.2 + 0.25 (1.25 - 0.2).
    cp = _params(progress_distance=0.4, progress_heading=1.0, progress_catchup=4.0,
                 progress_max=1.5)
    ref = _table(Circle(radius=1.0, omega=0.1))
    st = np.zeros(KC.N_CTRL_STATE)
    K.adrc_reset(st, cp, 1.0, 0.0, 0.0, ref, 0)
    k = 200
    st[K.S_PROG_LAG], st[K.S_PROG_RATE] = 1.0, 0.8
    p = ref[k - 50]
    x, y = p[XR] + 0.3, p[YR]
    st[K.S_REF_UNWRAP] = 0.75  # last yaw target; heading 0
    row = np.zeros((1, ref.shape[1]))
    K.progress_row(st, cp, x, y, 0.0, ref, k, row)
    goal = 0.2 + 0.25 * (1.25 - 0.2)
    new = 0.8 + H / (1.0 + H) * (goal - 0.8)
    assert st[K.S_PROG_RATE] == pytest.approx(new, rel=1e-9)
    assert st[K.S_PROG_LAG] == pytest.approx(1.0 + H * (1.0 - new), rel=1e-9)
    # the geometry at the path time t - lag, the speed scaled by the old rate 0.8
    assert row[0, XR] == pytest.approx(p[XR], abs=1e-9)
    assert row[0, PSIR] == pytest.approx(p[PSIR], abs=1e-9)
    assert row[0, VYR] == pytest.approx(0.8 * p[VYR], abs=1e-9)
    assert row[0, RR] == pytest.approx(0.8 * 0.1, abs=1e-9)


def test_speed_gate_brakes_on_the_excess_over_the_gated_cap():
    # u = 0.2 m/s, v_ref 0.1, margin 0.1, heading error pi/3 (cos 1/2), m = 2:
    # cap = 0.2 * 0.25 = 0.05; tau_u <= kd (0.05 - 0.2) / b0.
    cfg = ADRCPlusConfig(speed_gate=2.0, speed_margin=0.1, surge_gate=0.0)
    cp = cfg.as_array(H)
    q = ThrusterParams().as_array()
    st = np.zeros(KC.N_CTRL_STATE)
    st[K.SX + K.Z2] = 0.2
    tu, tr = K._shape_demand(st, cp, q, 1.0, 0.0, math.pi / 3, 0.0, 1.0, 0.0, 0.1)
    assert tu == pytest.approx(cfg.x.kd * (0.05 - 0.2) / cfg.x.b0, rel=1e-12)
    # below the cap nothing changes
    st[K.SX + K.Z2] = 0.04
    assert K._shape_demand(st, cp, q, 1.0, 0.0, math.pi / 3, 0.0, 1.0, 0.0, 0.1)[0] == 1.0


def test_yaw_preview_steers_by_the_row_ahead():
    # sideslip off: the yaw target is the LOS course of the row 2 s (100 rows) ahead,
    # atan2(vy + kb ey, vx + kb ex) at that row.
    cfg = ADRCPlusConfig(yaw_preview=2.0, sideslip=False, current_gain=0.0)
    cp = cfg.as_array(H)
    q = ThrusterParams().as_array()
    ref = _table(Circle(radius=1.0, omega=0.1), 600)
    st = np.zeros(KC.N_CTRL_STATE)
    out = np.zeros(KO.N_CTRL_OUT)
    K.adrc_reset(st, cp, 1.0, -0.1, 1.5, ref, 0)
    K.adrc_step(st, cp, q, 1.0, -0.1, 1.5, ref, 50, out)
    r = ref[150]
    kb = cfg.los_gain
    want = math.atan2(r[VYR] + kb * (r[YR] + 0.1), r[VXR] + kb * (r[XR] - 1.0))
    assert out[KO.O_PSI_D] == pytest.approx(want, abs=1e-12)


@pytest.mark.parametrize("sets", [
    ["controller.progress_distance=0.4", "controller.progress_heading=1.0",
     "controller.progress_catchup=3", "controller.progress_max=2", "controller.speed_gate=2"],
    ["controller.yaw_preview=3", "controller.yaw_brake=0.6"],
    ["controller.approach_distance=0.3", "controller.approach_brake=0.9",
     "controller.approach_margin=0.2", "controller.speed_gate=1"],
    # the start's course lies behind the heading: tail-first, approach handed over once
    ["initial.pose=[0.3, -0.8, -2.0]", "controller.reverse=true",
     "controller.approach_distance=0.3", "controller.approach_heading=0.5",
     "controller.approach_brake=0.6", "controller.approach_once=true"],
    ["initial.pose=[0.3, -0.8, -2.0]", "controller.reverse=true", "controller.speed_gate=2"],
])
def test_kernels_match_plain_python_with_the_mission_options(sets):
    sc = load_scenario("adrc-plus-circle", ["simulation.duration=40",
                                            "initial.pose=[0.3, -0.8, 2.5]", *sets])
    states = np.array(baseline.simulate(sc, seed=4))
    res = simulate(sc, seed=4, progress=None)
    assert np.max(np.abs(states - res.trace[:, 1:7])) < 1e-9


def test_options_off_are_the_clock():
    sc = load_scenario("adrc-plus-circle", ["simulation.duration=20"])
    assert sc.controller.progress_distance == 0 and sc.controller.yaw_preview == 0
    assert sc.controller.speed_gate == 0 and sc.controller.approach_distance == 0


def test_approach_phase_blends_the_braking_share_and_the_speed_margin():
    # d = 0.15 m with D = 0.2: weight 1 - ramp = 1 - (2 - 1.5) = 0.5
    cp = _params(approach_distance=0.2, approach_brake=0.9, approach_margin=0.3,
                 yaw_brake=0.1, speed_margin=0.1)
    ref = _table(Straight(start=(0.0, 0.0), heading=0.0, speed=0.1))
    st = np.zeros(KC.N_CTRL_STATE)
    K._approach(st, cp, ref[5, XR], ref[5, YR] + 0.15, 0.0, ref, 5)
    assert st[K.S_APPROACH] == pytest.approx(0.5, abs=1e-12)
    assert K._speed_margin(st, cp) == pytest.approx(0.2, abs=1e-12)
    K._approach(st, cp, ref[5, XR], ref[5, YR] + 0.09, 0.0, ref, 5)
    assert st[K.S_APPROACH] == 0.0 and K._speed_margin(st, cp) == 0.1


def test_validation():
    with pytest.raises(ConfigError, match="progress_max"):
        ADRCPlusConfig(progress_distance=0.3, progress_max=0.5)
    with pytest.raises(ConfigError, match="yaw_preview"):
        ADRCPlusConfig(progress_distance=0.3, yaw_preview=5.0)
    with pytest.raises(ConfigError, match="speed_gate"):
        ADRCPlusConfig(speed_gate=-1.0)
    with pytest.raises(ConfigError, match="progress_distance needs the whole reference"):
        ADRCController(ADRCPlusConfig(progress_distance=0.3))


def test_shipped_adrc_plus_is_the_tuned_one():
    tuned = load_scenario("tuned-adrc-plus").controller
    for name in ("adrc-plus-circle", "adrc-plus-straight"):
        assert load_scenario(name).controller == tuned, (
            f"{name} must carry tuned-adrc-plus's [controller] (copy it after re-tuning)")


def test_reverse_travels_tail_first_when_the_course_is_behind():
    # Robot on the line's start, heading pi - 0.2 against a path heading 0: the LOS
    # course atan2(0, 0.1) is 0 (no offset), |wrap(0 - (pi - 0.2))| > pi/2: tail-first;
    # the heading target is the course plus pi (+-pi; sideslip off), a turn of 0.2 rad.
    cfg = ADRCPlusConfig(reverse=True, sideslip=False, current_gain=0.0)
    cp = cfg.as_array(H)
    ref = _table(Straight(start=(0.0, 0.0), heading=0.0, speed=0.1))
    st = np.zeros(KC.N_CTRL_STATE)
    K.adrc_reset(st, cp, 0.0, 0.0, math.pi - 0.2, ref, 0)
    assert st[K.S_TAIL] == math.pi
    assert abs(K._yaw_target(st, cp, 0.0, 0.0, ref, 0)) == pytest.approx(math.pi, abs=1e-12)
    # within 90 degrees of the course: nose-first, target the course itself
    K.adrc_reset(st, cp, 0.0, 0.0, 1.5, ref, 0)
    assert st[K.S_TAIL] == 0.0
    assert K._yaw_target(st, cp, 0.0, 0.0, ref, 0) == pytest.approx(0.0, abs=1e-12)
    # off by default: never tail-first
    st2 = np.zeros(KC.N_CTRL_STATE)
    K.adrc_reset(st2, _params(sideslip=False), 0.0, 0.0, math.pi - 0.2, ref, 0)
    assert st2[K.S_TAIL] == 0.0


def test_reverse_shapes_surge_along_the_travel_direction():
    # Tail-first, heading error 0: a backward push (-1 N) is "forward" and passes the
    # surge gate; the robot already moves backward at 0.25 m/s > v_ref + margin = 0.2,
    # so the speed margin cuts it to 0.  A forward push (+1 N) is braking: untouched.
    cfg = ADRCPlusConfig(surge_gate=2.0, speed_margin=0.1)
    cp = cfg.as_array(H)
    q = ThrusterParams().as_array()
    st = np.zeros(KC.N_CTRL_STATE)
    st[K.S_TAIL] = math.pi
    st[K.SX + K.Z2] = -0.1  # heading 0 (c = 1, s = 0): 0.1 m/s backward, below the cap
    assert K._shape_demand(st, cp, q, -1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.1)[0] == -1.0
    st[K.SX + K.Z2] = -0.25
    assert K._shape_demand(st, cp, q, -1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.1)[0] == 0.0
    assert K._shape_demand(st, cp, q, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.1)[0] == 1.0
    # heading error pi/3 to the (reversed) target: gate cos^2 = 1/4 on the backward push
    st[K.SX + K.Z2] = 0.0
    tu = K._shape_demand(st, cp, q, -1.0, 0.0, math.pi / 3, 0.0, 1.0, 0.0, 0.1)[0]
    assert tu == pytest.approx(-0.25, rel=1e-12)


def test_approach_once_never_returns():
    # D = 0.2: 0.3 m away -> weight 1; 0.05 m -> 0; 0.3 m again -> stays 0 with
    # approach_once, back to 1 without.
    ref = _table(Straight(start=(0.0, 0.0), heading=0.0, speed=0.1))
    for once, last in ((True, 0.0), (False, 1.0)):
        cp = _params(approach_distance=0.2, approach_once=once)
        st = np.zeros(KC.N_CTRL_STATE)
        K.adrc_reset(st, cp, ref[0, XR], ref[0, YR] + 0.3, 0.0, ref, 0)
        assert st[K.S_APPROACH] == 1.0
        K._approach(st, cp, ref[5, XR], ref[5, YR] + 0.05, 0.0, ref, 5)
        assert st[K.S_APPROACH] == 0.0
        K._approach(st, cp, ref[6, XR], ref[6, YR] + 0.3, 0.0, ref, 6)
        assert st[K.S_APPROACH] == last


def test_hold_estimate_steers_by_the_observers_position():
    # Reference at rest at the origin, heading 0.4.  Measured 1 cm east of it (within
    # the 1.5 cm radius: hold heading 0.4), but the ESOs put the robot 3 cm north:
    # with hold_estimate the course is atan2(kb (0 - 0.03), kb (0 - 0)) = -pi/2.
    ref = np.zeros((3, N_REF))
    ref[:, PSIR] = 0.4
    for est, want in ((False, 0.4), (True, -math.pi / 2)):
        cp = _params(hold_radius=0.015, hold_estimate=est, sideslip=False, current_gain=0.0)
        st = np.zeros(KC.N_CTRL_STATE)
        st[K.SX + K.Z1], st[K.SY + K.Z1] = 0.0, 0.03
        assert K._yaw_target(st, cp, 0.01, 0.0, ref, 1) == pytest.approx(want, abs=1e-12)


def test_kernels_match_plain_python_holding_a_point_by_the_estimates():
    # a line at speed 0: the reference rests at (-2, -2) with heading 0
    sc = load_scenario("adrc-plus-straight", [
        "simulation.duration=30", "trajectory.speed=0.0", "initial.pose=[-1.95, -1.9, 0.3]",
        "controller.hold_estimate=true", "controller.hold_radius=0.01"])
    states = np.array(baseline.simulate(sc, seed=2))
    res = simulate(sc, seed=2, progress=None)
    assert np.max(np.abs(states - res.trace[:, 1:7])) < 1e-9


def test_approach_heading_counts_a_robot_pointing_away():
    # On the reference point (d = 0) but 0.45 rad off the last target with E = 0.6:
    # weight 1 - ramp(0.45, 0.6) = 1 - (2 - 1.5) = 0.5; 0.2 rad: 0.
    cp = _params(approach_distance=0.2, approach_heading=0.6)
    ref = _table(Straight(start=(0.0, 0.0), heading=0.0, speed=0.1))
    st = np.zeros(KC.N_CTRL_STATE)
    st[K.S_REF_UNWRAP] = 0.45
    K._approach(st, cp, ref[5, XR], ref[5, YR], 0.0, ref, 5)
    assert st[K.S_APPROACH] == pytest.approx(0.5, abs=1e-12)
    K._approach(st, cp, ref[5, XR], ref[5, YR], 0.25, ref, 5)
    assert st[K.S_APPROACH] == 0.0
