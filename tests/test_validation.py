"""One validation path: TOML files, --set overrides and simulate_batch overrides."""

import numpy as np
import pytest

import bsrtrack as bt
from bsrtrack.errors import ConfigError
from bsrtrack.kernels import tracking as K
from bsrtrack.scenario import load_scenario, scenario_from_dict


def _toml_error(tmp_path, section, key, value_text):
    path = tmp_path / "s.toml"
    path.write_text(f"[simulation]\nduration = 1.0\n[{section}]\n{key} = {value_text}\n")
    with pytest.raises(ConfigError) as exc:
        load_scenario(path)
    return str(exc.value)


def _set_error(key, value_text):
    with pytest.raises(ConfigError) as exc:
        load_scenario("paper-circle", [f"{key}={value_text}"])
    return str(exc.value)


def _batch_error(key, values):
    sc = load_scenario("paper-circle", ["simulation.duration=1"])
    with pytest.raises(ConfigError) as exc:
        bt.simulate_batch(sc, len(values), {key: values})
    return str(exc.value)


# (key, TOML text, batch values, the whole message)
SAME = [
    ("disturbance.hold", '"false"', np.array(["false"]),
     "disturbance.hold must be an integer, got 'false'"),
    ("disturbance.hold", "2.7", np.array([2.7]),
     "disturbance.hold must be an integer, got 2.7"),
    ("camera.latency", "2.7", [2.7], "camera.latency must be an integer, got 2.7"),
    ("propellers.fail_index", "4.9", np.array([4.9]),
     "propellers.fail_index must be an integer, got 4.9"),
    ("propellers.fail_index", "5", np.array([5]),
     "propellers.fail_index must be an integer from 0 to 4, got 5"),
    ("disturbance.hold", str(2**63), np.array([2**63], dtype=np.uint64),
     "disturbance.hold must be an integer from 1 to 9007199254740992, got 9223372036854775808"),
    ("plant.m11", "-1.0", np.array([-1.0]), "plant.m11 must be a finite number > 0, got -1.0"),
    ("plant.m11", "true", np.array([True]), "plant.m11 must be a number, got True"),
    ("controller.yaw.b0", "0.0", np.array([0.0]),
     "controller.yaw.b0 must be a finite nonzero number, got 0.0"),
    ("disturbance.current.velocity", "[1.0, 2.0, 3.0]", np.array([[1.0, 2.0, 3.0]]),
     "disturbance.current.velocity must be 2 numbers [vcx, vcy], got (1.0, 2.0, 3.0)"),
    ("thrusters.f_max", "0.5", np.array([0.5]),
     "thrusters.f_static must lie strictly between f_min and f_max, "
     "got 'f_min=0.0, f_static=1.0, f_max=0.5'"),
    ("plant.m12", "1.0", np.array([1.0]),
     "unknown key plant.m12; valid keys of plant: d11, d22, d33, m11, m22, m33"),
]


@pytest.mark.parametrize("key,text,values,message", SAME)
def test_toml_set_and_batch_give_the_same_message(tmp_path, key, text, values, message):
    section, _, name = key.rpartition(".")
    assert _toml_error(tmp_path, section, name, text) == message
    assert _set_error(key, text) == message
    assert _batch_error(key, values) == message


def test_batch_overrides_are_not_coerced_silently():
    sc = load_scenario("paper-circle", ["simulation.duration=1"])
    # Integral floats are integers; the batch keeps them exactly.
    b = bt.simulate_batch(sc, 2, {"disturbance.hold": np.array([1.0, 3.0])}, keep="full")
    assert [b._scenarios[i].disturbance.hold for i in range(2)] == [1, 3]
    assert b.run(1).scenario.disturbance.hold == 3
    # A boolean field takes booleans only.
    with pytest.raises(ConfigError, match="^controller.feedforward must be true or false, got 1$"):
        bt.simulate_batch(sc, 1, {"controller.feedforward": np.array([1])})


@pytest.mark.parametrize("override,message", [
    ("simulation.substeps=9223372036854775807",
     "simulation.substeps must be an integer from 1 to 10000, got 9223372036854775807"),
    ("simulation.seed=-1", "simulation.seed must be an integer from 0 to 9223372036854775807, got -1"),
    ("simulation.duration=150.01",
     "simulation.duration must be a whole number of control periods (0.02 s); "
     "nearest valid: 150, got 150.01"),
    ("simulation.duration=0.005",
     "simulation.duration must be at least one control period (0.02 s), got 0.005"),
    ("simulation.duration=1e300",
     "simulation.duration must be at most 2147483647 control periods (4.29497e+07 s), got 1e+300"),
    ("camera.rate=17.0", "camera.rate must divide the control rate 50 Hz (e.g. 25 or 50), got 17.0"),
    ("plant.m11=1e400", "plant.m11 must be a finite number > 0, got inf"),
])
def test_bounds_and_cross_field_rules(override, message):
    with pytest.raises(ConfigError) as exc:
        load_scenario("paper-circle", [override])
    assert str(exc.value) == message


def test_duration_nearest_valid_value_is_a_whole_number_of_periods():
    with pytest.raises(ConfigError, match=r"nearest valid: 10.03, got 10.034"):
        load_scenario("paper-circle", ["simulation.control_rate=100", "simulation.duration=10.034"])
    sc = load_scenario("paper-circle", ["simulation.control_rate=100", "simulation.duration=10.03"])
    assert sc.simulation.n_steps == 1003


def test_td_step_follows_the_control_period_unless_set():
    sc = load_scenario("paper-circle", ["simulation.control_rate=100"])
    cp = sc.controller.as_array(sc.simulation.period)
    for ch in (K.CH_X, K.CH_Y, K.CH_YAW):
        assert cp[ch + K.AC_TD_H] == 0.01
    sc = load_scenario("paper-circle", ["simulation.control_rate=100", "controller.yaw.h=0.02"])
    cp = sc.controller.as_array(sc.simulation.period)
    assert cp[K.CH_X + K.AC_TD_H] == 0.01 and cp[K.CH_YAW + K.AC_TD_H] == 0.02


def test_a_trace_that_does_not_fit_is_refused_before_allocating():
    # 2**31 - 1 periods x 69 trace columns is about 1.1 TB: refused with the size.
    sc = load_scenario("paper-straight", ["simulation.duration=42949672.94"])
    with pytest.raises(ConfigError, match=r"^simulation.duration = 4.29497e\+07 s \(2147483647 "
                       r"control periods\) needs \d+\.\d GiB for its trace and reference, "):
        bt.simulate(sc)


def test_round_trip_through_to_dict():
    for name in bt.list_scenarios():
        sc = load_scenario(name)
        assert scenario_from_dict(sc.to_dict()) == sc


@pytest.mark.parametrize("key,value", [
    ("controller.yaw.kp", 0.3), ("disturbance.current.velocity", [0.01, -0.02]),
    ("model.m11", 6.0), ("disturbance.events", [{"kind": "impulse", "t": 1.0}]),
    ("initial.pose", np.array([0.5, 0.5, 0.1])), ("camera.latency", np.int64(2)),
])
def test_batch_scenario_equals_the_file_path(key, value):
    from bsrtrack.scenario import ScenarioEditor
    sc = load_scenario("adrc-plus-circle")
    data = sc.to_dict()
    node = data
    for part in key.split(".")[:-1]:
        node = node.setdefault(part, {})
    node[key.split(".")[-1]] = value.tolist() if isinstance(value, np.ndarray) else (
        value.item() if isinstance(value, np.generic) else value)
    assert ScenarioEditor(sc, [key]).with_values({key: value}) == scenario_from_dict(data)
