"""The tracking framework (Section III): hand-checked steps, and one source of truth."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from bsrtrack import ADRCConfig, ADRCController, ChannelGains, ConfigError, load_scenario, simulate


def euler_config(**kw):
    return ADRCConfig(eso="euler", **kw)


def test_at_rest_on_the_reference_gives_static_forces():
    # No error, no rate, heading along the path: every channel outputs zero
    # and each propeller gives f_static.
    psi = 0.2
    pose = (0.5, -0.3, psi)
    ref = (0.5, -0.3, 0.1 * math.cos(psi), 0.1 * math.sin(psi))
    ctrl = ADRCController(euler_config(yaw_reference="los"))
    ctrl.reset(pose, ref)
    f = ctrl.step(0.0, pose, ref)
    assert_allclose(f, [1.0, 1.0, 1.0, 1.0], atol=1e-12)


def test_first_step_hand_value():
    # Robot at the origin facing +x, reference at (1, 0).  ESOs start at the
    # measurement and see no input yet, so z = 0; the X TD starts at x = 0 and
    # its first update gives v1 = 0, v2 = h fhan(-1, 0, 2, 0.3) = 0.02 * 2 (the
    # bang-bang zone).  PD: u0 = kd * 0.04 = 0.16; eq. 11: tau_x = 0.16/0.24.
    # Yaw: beta = atan2(0, 1) = 0 = psi, so tau_r = 0.  Eq. 16: tau_u = tau_x.
    ctrl = ADRCController(euler_config())
    ctrl.reset((0.0, 0.0, 0.0), (1.0, 0.0))
    f = ctrl.step(0.0, (0.0, 0.0, 0.0), (1.0, 0.0))
    tau_u = 0.16 / 0.24
    assert ctrl.demanded_wrench == pytest.approx((tau_u, 0.0), abs=1e-12)
    assert_allclose(f, [1 - tau_u / 4, 1 + tau_u / 4, 1 + tau_u / 4, 1 - tau_u / 4],
                    atol=1e-12)
    assert ctrl.scale == 1.0


def test_surge_combines_x_and_y_commands_eq_16():
    # Heading 90 deg and the reference straight ahead in +y: only the Y
    # channel acts, and tau_u = tau_y sin(psi).
    ctrl = ADRCController(euler_config())
    psi = math.pi / 2
    ctrl.reset((0.0, 0.0, psi), (0.0, 1.0))
    ctrl.step(0.0, (0.0, 0.0, psi), (0.0, 1.0))
    assert ctrl.demanded_wrench[0] == pytest.approx(0.16 / 0.24, rel=1e-12)


def test_yaw_is_blind_to_the_branch_of_psi():
    # A heading that crosses +-pi, reported wrapped to [-pi, pi) or as a
    # continuous angle, must give the same commands (unwrapping, wrapped errors).
    ref = (-1.0, 0.0, -0.1, 0.0)  # path heading pi
    psis = np.pi - 0.05 + 0.004 * np.arange(30)
    outs = []
    for wrap in (True, False):
        ctrl = ADRCController(euler_config(yaw_reference="los"))
        cmds = []
        for k, psi in enumerate(psis):
            p = (psi + np.pi) % (2 * np.pi) - np.pi if wrap else psi
            if k == 0:
                ctrl.reset((0.0, 0.0, p), ref)
            ctrl.step(0.02 * k, (0.0, 0.0, p), ref)
            cmds.append(ctrl.demanded_wrench)
        outs.append(np.array(cmds))
    assert_allclose(outs[0], outs[1], rtol=1e-9, atol=1e-12)
    assert np.abs(outs[0][:, 1]).max() < 1.0


def test_controller_object_reproduces_simulation_bit_for_bit():
    # The hardware path (ADRCController.step) and the simulator run one kernel.
    sc = load_scenario("paper-circle", ["simulation.duration=10"])
    res = simulate(sc)
    ctrl = ADRCController(sc.controller, sc.thrusters, sc.simulation.period)
    forces = []
    for k, t in enumerate(res["t"]):
        # What the (ideal) camera delivered: psi wrapped to [-pi, pi).
        pose = (res["x_meas"][k], res["y_meas"][k], res["psi_meas"][k])
        ref = (res["xr"][k], res["yr"][k], res["vxr"][k], res["vyr"][k])
        if k == 0:
            ctrl.reset(pose, ref)
        forces.append(ctrl.step(t, pose, ref))
    want = np.column_stack([res[f"f{i}"] for i in range(1, 5)])
    assert_array_equal(np.array(forces), want)


def test_channel_units_deg_converts_per_degree_values():
    g = ChannelGains(r0=200.0, b0=16.55, units="deg")
    fields = g.as_fields(0.02)
    assert fields["r0"] == pytest.approx(200.0 * math.pi / 180)
    assert fields["b0"] == pytest.approx(16.55 * math.pi / 180)
    assert fields["kp"] == 4.0  # not an angle: unchanged
    assert fields["td_h"] == 0.02  # h unset: the control period


def test_bad_controller_values():
    with pytest.raises(ConfigError, match="h"):
        ChannelGains(h=0.0)
    with pytest.raises(ConfigError, match="b0"):
        ChannelGains(b0=0.0)
    with pytest.raises(ConfigError, match="yaw_reference"):
        ADRCConfig(yaw_reference="north")
    with pytest.raises(ConfigError, match="period"):
        ADRCController(period=-0.02)
