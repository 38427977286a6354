"""One closed loop: Python-driven controllers equal compiled ones; outcome codes; ESO timing."""

import dataclasses
import math

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from bsrtrack import ADRCController, check_controller, load_scenario, simulate
from bsrtrack.baselines import PIDConfig
from bsrtrack.checks import ControllerCheckError
from bsrtrack.kernels import loop as L
from bsrtrack.kernels.metrics import N_MET
from bsrtrack.kernels.reference import N_REF
from bsrtrack.simulation import scenario_vectors

# A scenario that exercises every part of the loop: noisy, late, dropping
# camera; propeller dynamics; current, waves, uniform forces.
_BUSY = ["camera.rate=25.0", "camera.noise=[0.003, 0.003, 0.005]", "camera.latency=2",
         "camera.dropout=0.05", "propellers.time_constant=0.1", "propellers.rate_limit=5.0",
         "disturbance.current.velocity=[0.02, -0.01]", "disturbance.current.gm_sigma=0.005",
         "disturbance.wave.amplitude=[0.05, 0.05, 0.002]", "disturbance.wave.omega=0.8",
         "simulation.duration=40.0"]


def _python_adrc(sc):
    return ADRCController(sc.controller, sc.thrusters, sc.simulation.period)


@pytest.mark.parametrize("name", ["paper-circle", "adrc-plus-circle", "paper-straight-los"])
def test_python_driven_adrc_equals_the_compiled_loop_in_every_column(name):
    sc = load_scenario(name, _BUSY)
    compiled = simulate(sc, seed=4)
    python = simulate(sc, seed=4, controller=_python_adrc(sc))
    assert python.names == compiled.names
    assert python.trace.shape == compiled.trace.shape
    for j, col in enumerate(compiled.names):
        assert_array_equal(python.trace[:, j], compiled.trace[:, j], err_msg=col)
    # The internals are recorded, not zero or NaN.
    assert np.all(np.isfinite(python["eso_psi3"])) and np.any(python["eso_psi3"] != 0.0)
    for key, value in compiled.metrics.items():
        assert python.metrics[key] == value, key


def test_python_driven_pid_equals_compiled_and_records_nan_internals():
    sc = load_scenario("paper-circle-los", ["simulation.duration=20.0"])
    sc = dataclasses.replace(sc, controller=PIDConfig())
    compiled = simulate(sc)
    python = simulate(sc, controller=sc.controller.make(sc.thrusters, sc.simulation.period))
    assert_array_equal(python.trace, compiled.trace)  # NaN == NaN for assert_array_equal
    assert np.all(np.isnan(python["td_x1"])) and np.all(np.isnan(python["eso_psi3"]))


def test_python_loop_records_the_same_every_nth_row():
    sc = load_scenario("paper-circle", ["simulation.duration=10.0"])
    compiled = simulate(sc, record_every=7)
    python = simulate(sc, record_every=7, controller=_python_adrc(sc))
    assert_array_equal(python.trace, compiled.trace)
    assert len(compiled.trace) == math.ceil(500 / 7)


class _Forces:
    """A controller that holds the static thrust, failing on demand."""

    def __init__(self, fail_at=None, forces=(1.0, 1.0, 1.0, 1.0)):
        self.fail_at, self.forces, self.k = fail_at, forces, 0

    def reset(self, pose, reference):
        self.k = 0

    def step(self, t, pose, reference):
        if self.k == self.fail_at:
            raise RuntimeError("sensor timeout")
        self.k += 1
        return self.forces


def test_controller_exception_ends_the_run_with_its_message():
    sc = load_scenario("paper-circle", ["simulation.duration=2.0"])
    res = simulate(sc, controller=_Forces(fail_at=5))
    assert res.outcome == "controller_error" and not res.success
    assert res.message == "controller failed at step 5: RuntimeError: sensor timeout"
    assert res.metrics["steps_done"] == 5
    assert len(res.trace) == 5


def test_controller_returning_three_forces_is_a_controller_error():
    sc = load_scenario("paper-circle", ["simulation.duration=2.0"])
    res = simulate(sc, controller=_Forces(forces=(1.0, 1.0, 1.0)))
    assert res.outcome == "controller_error"
    assert res.message == "controller failed at step 0: ValueError: step() returned (3,) forces, not 4"


def test_controller_without_internals_records_nan_there():
    sc = load_scenario("paper-circle", ["simulation.duration=2.0"])
    res = simulate(sc, controller=_Forces())
    assert res.outcome == "completed"
    assert np.all(np.isnan(res["eso_x1"])) and np.all(np.isnan(res["tau_u"]))
    assert_array_equal(res["f2"], 1.0)


def test_unknown_controller_type_code_is_a_controller_error_not_an_adrc():
    sc = load_scenario("paper-circle", ["simulation.duration=2.0"])
    v = scenario_vectors(sc)
    cp = v.controller.copy()
    cp[0] = 7.0
    rec, met = np.zeros((100, L.N_TRACE)), np.zeros(N_MET)
    code = L.run_closed_loop(v.x0, v.plant, v.thrusters, v.disturbance, v.camera, v.propellers,
                             v.reference, cp, v.sim, 0, rec, met)
    assert code == L.OUTCOME_CONTROLLER_ERROR
    assert met[L.M_STEPS_DONE] == 0
    assert L.run_closed_loop(v.x0, v.plant, v.thrusters, v.disturbance, v.camera, v.propellers,
                             v.reference, v.controller, v.sim, 0, rec, met) == L.OUTCOME_COMPLETED


def _ref_at(x, y):
    ref = np.zeros((1, N_REF))
    ref[0, 0], ref[0, 1] = x, y
    return ref


@pytest.mark.parametrize("state, expected", [
    ((950.0, 3.0, 0.1, 0.1, 0.0, 0.0), L.RUNNING),  # far from the origin, near the reference
    ((950.0 + 49.9, 3.0, 0.1, 0.1, 0.0, 0.0), L.RUNNING),
    ((950.0 + 50.1, 3.0, 0.1, 0.1, 0.0, 0.0), L.OUTCOME_OUT_OF_BOUNDS),
    ((950.0, 3.0, 0.1, 10.1, 0.0, 0.0), L.OUTCOME_OUT_OF_BOUNDS),  # u > 10 m/s
    ((950.0, 3.0, 0.1, 0.0, 0.0, -10.1), L.OUTCOME_OUT_OF_BOUNDS),  # |r| > 10 rad/s
    ((950.0, 3.0, math.nan, 0.0, 0.0, 0.0), L.OUTCOME_NONFINITE),
    ((950.0, math.inf, 0.0, 0.0, 0.0, 0.0), L.OUTCOME_NONFINITE),
    ((950.0, 3.0, 0.0, 0.0, math.nan, 0.0), L.OUTCOME_NONFINITE),
])
def test_divergence_is_relative_to_the_reference(state, expected):
    assert L.check_state(np.array(state), _ref_at(950.0, 3.0), 0, 50.0, 10.0) == expected


def test_a_run_beyond_diverge_distance_ends_out_of_bounds():
    # paper-circle starts 1.4 m from its reference point.
    sc = load_scenario("paper-circle", ["simulation.diverge_distance=0.5"])
    res = simulate(sc)
    assert res.outcome == "out_of_bounds" and not res.success
    assert res.metrics["steps_done"] == 1
    assert res.message.startswith("diverged at t = 0.02 s (beyond simulation.diverge_distance")


def test_check_controller_runs_the_python_path():
    sc = load_scenario("paper-circle-los")
    summary = check_controller(_python_adrc(sc), scenario=sc, duration=4.0)
    assert summary["steps"] == 200
    with pytest.raises(ControllerCheckError, match="^the controller raised an error: controller "
                                                   "failed at step 3: RuntimeError: sensor "
                                                   "timeout$"):
        check_controller(_Forces(fail_at=3), scenario=sc, duration=1.0)


def test_textbook_eso_law_uses_the_previous_estimate_then_advances_with_this_input():
    sc = load_scenario("paper-straight-los")
    h = sc.simulation.period
    pose0, pose1 = (-1.0, -2.0, 0.785), (-0.99, -2.01, 0.78)
    row = np.array([0.0, 0.0, 0.106, 0.106, 0.0, 0.0, 0.785, 0.0])
    ctrl = {m: ADRCController(dataclasses.replace(sc.controller, eso=m), sc.thrusters, h)
            for m in ("euler", "textbook")}
    for c in ctrl.values():
        c.reset(pose0, row)
    f0 = {m: c.step(0.0, pose0, row) for m, c in ctrl.items()}
    # Step 0: both laws see z0 = (measurement, 0, 0), so the forces agree.
    assert_array_equal(f0["euler"], f0["textbook"])
    tb = ctrl["textbook"]
    d = dict(zip(("td_x1", "td_x2", "td_y1", "td_y2", "td_psi1", "td_psi2", "eso_x1", "eso_x2",
                  "eso_x3"), tb.diagnostics()[:9], strict=True))
    # Textbook: after the law, z advances by forward Euler with y0 and this
    # step's input u0 (the applied X force): e = y0 - z1 = 0, so z1 stays,
    # z2 = h b0 u0, z3 = 0.
    tau_u = tb.applied_wrench[0]
    u0 = math.cos(pose0[2]) * tau_u
    b0 = sc.controller.x.b0
    assert d["eso_x1"] == pose0[0]
    assert d["eso_x2"] == pytest.approx(h * b0 * u0, rel=1e-12)
    assert d["eso_x3"] == 0.0
    # Euler (as the tracking framework runs it) has not moved yet: it takes
    # u0 only at the next step.
    de = ctrl["euler"].diagnostics()
    assert de[7] == 0.0
    # Step 1: the textbook law does not see y1 yet; its forces differ.
    f1 = {m: c.step(h, pose1, row) for m, c in ctrl.items()}
    assert not np.array_equal(f1["euler"], f1["textbook"])


# Final-window e_d [m] of paper-straight-los, seed 0, from `python studies/eso_timing.py`
# (docs/paper-notes.md): the textbook order equals ZOH here to 1e-4 m, Euler lags 3 mm.
@pytest.mark.parametrize("eso, ed_ss", [("zoh", 0.0870), ("euler", 0.0900), ("textbook", 0.0870)])
def test_each_eso_timing_on_the_straight_line(eso, ed_ss):
    res = simulate(load_scenario("paper-straight-los", [f"controller.eso=\"{eso}\""]),
                   record_every=0)
    assert res.success
    assert res.metrics["ed_ss"] == pytest.approx(ed_ss, abs=1e-4)


def test_batch_returns_outcome_codes():
    from bsrtrack import simulate_batch
    b = simulate_batch(load_scenario("paper-circle", ["simulation.duration=4.0"]), seeds=3)
    assert_array_equal(b.outcomes, [L.OUTCOME_COMPLETED] * 3)
    assert (b.status == "lost").all()  # completed, but 4 s is too short to converge
    far = load_scenario("paper-circle", ["simulation.duration=4.0",
                                         "simulation.diverge_distance=0.5"])
    b = simulate_batch(far, seeds=2)
    assert_array_equal(b.outcomes, [L.OUTCOME_OUT_OF_BOUNDS] * 2)
    assert (b.status == "diverged").all()


def test_a_hold_beyond_int64_is_one_draw_for_the_run():
    from bsrtrack.disturbances import Disturbance
    from bsrtrack.kernels.environment import DP_HOLD, disturbance_forces
    dp = Disturbance().as_array()
    first, later = np.zeros(3), np.zeros(3)
    disturbance_forces(dp, 11, 0, 0.0, first)
    dp[DP_HOLD] = 2.0 ** 63  # int() of it would overflow to a negative hold
    disturbance_forces(dp, 11, 10**6, 2e4, later)
    assert_array_equal(later, first)
    assert np.all(first != 0.0)
    dp[DP_HOLD] = 1.0
    disturbance_forces(dp, 11, 10**6, 2e4, later)
    assert not np.array_equal(later, first)
