"""ADRC+ on the as-printed robot (issue targets, on fewer seeds than the report)."""

import numpy as np
import pytest

from bsrtrack import load_scenario, simulate, simulate_batch
from bsrtrack.controller import ADRCPlusConfig
from bsrtrack.experiments.adrc_plus import mismatch_overrides, render, step_time_us


@pytest.fixture(scope="module")
def runs():
    out = {}
    over = mismatch_overrides(6)
    for p in ("straight", "circle"):
        sc = load_scenario(f"adrc-plus-{p}")
        out[p] = (simulate_batch(sc, 6).metrics, simulate_batch(sc, 6, over).metrics)
    return out


def test_presets_use_the_as_printed_robot():
    for p in ("straight", "circle"):
        sc = load_scenario(f"adrc-plus-{p}")
        assert isinstance(sc.controller, ADRCPlusConfig)
        assert sc.thrusters.a == 0.0275 and sc.plant.m33 == 4.0
        assert sc.disturbance.tau_u == 0.1 and sc.disturbance.tau_r == 0.008


def test_millimetre_tracking(runs):
    assert np.mean(runs["straight"][0]["ed_ss"]) <= 0.002
    assert np.mean(runs["circle"][0]["ed_ss"]) <= 0.005


def test_converges_within_60_s(runs):
    for p in ("straight", "circle"):
        assert np.max(runs[p][0]["settling_time"]) < 60.0


def test_mismatch_at_most_doubles_the_error(runs):
    for p in ("straight", "circle"):
        nominal, mismatch = (np.mean(m["ed_ss"]) for m in runs[p])
        assert mismatch <= 2 * nominal
        assert runs[p][1]["converged"].all()


def test_mismatch_overrides_scale_every_parameter():
    over = mismatch_overrides(1000)
    assert set(over) == {f"plant.{f}" for f in ("m11", "m22", "m33", "d11", "d22", "d33")}
    f = over["plant.m11"] / 4.0
    assert f.min() >= 0.5 and f.max() <= 1.5 and abs(f.mean() - 1.0) < 0.03


def test_options_are_each_needed_on_the_circle():
    base = load_scenario("adrc-plus-circle")
    full = simulate(base, record_every=0).metrics["ed_ss"]
    for off in ("controller.feedforward=false", "controller.sideslip=false",
                "controller.yaw_feedforward=false"):
        assert simulate(load_scenario("adrc-plus-circle", [off]), record_every=0).metrics[
            "ed_ss"] > 10 * full, off


def test_compute_and_report():
    assert step_time_us(n=2000) < 50.0
    fake = {"seeds": 2, "adrc_plus_step_us": 1.0,
            "ablation": [{"reading": "x", "straight": dict.fromkeys(
                ("ed_ss", "etheta_ss_max", "settling_time"), 0.001),
                "circle": dict.fromkeys(("ed_ss", "etheta_ss_max", "settling_time"), 0.001)}],
            "adrc_plus_mismatch": {"straight": {"ed_ss": 0.001}, "circle": {"ed_ss": 0.001}}}
    assert "| x |" in render(fake)


def _one_step(cfg, psi, thrusters):
    from bsrtrack.controller import ADRCController
    ctrl = ADRCController(cfg, thrusters, period=0.02)
    ref = (0.01, 0.0, 0.1, 0.0, 0.0, 0.0)  # 1 cm ahead along +x, moving at 0.1 m/s
    ctrl.reset((0.0, 0.0, psi), ref)
    ctrl.step(0.0, (0.0, 0.0, psi), ref)
    return ctrl


def test_surge_gate_scales_forward_surge_by_cos_squared():
    """With room in the allocator, applied surge = demanded x cos(e_psi)^2 (gate n = 2);
    the yaw target here is the LOS course atan2(0 + kb*0, 0.1 + kb*0.01) ~ 0."""
    import math

    from bsrtrack.thrusters import ThrusterParams
    roomy = ThrusterParams(a=1.0, f_static=10.0, f_min=0.0, f_max=20.0)
    psi = 1.2
    on = _one_step(ADRCPlusConfig(surge_gate=2.0, speed_margin=0.0, sideslip=False), psi, roomy)
    off = _one_step(ADRCPlusConfig(surge_gate=0.0, speed_margin=0.0, sideslip=False), psi, roomy)
    tu_dem, _ = on.demanded_wrench
    assert tu_dem > 0 and off.applied_wrench[0] == pytest.approx(tu_dem)
    target = math.atan2(0.0, 0.1 + 0.1 * 0.01)
    assert on.applied_wrench[0] == pytest.approx(tu_dem * math.cos(target - psi) ** 2, rel=1e-9)
    assert on.scale < 1.0  # shaping is reported as saturation


def test_yaw_priority_gives_yaw_the_whole_margin():
    from bsrtrack.thrusters import ThrusterParams
    ctrl = _one_step(ADRCPlusConfig(yaw_priority=True, surge_gate=0.0), 1.2, ThrusterParams())
    tu, tr = ctrl.applied_wrench
    assert abs(tr) == pytest.approx(0.11) and tu == pytest.approx(0.0, abs=1e-12)
