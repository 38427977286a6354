"""Every run ends with a status; the CLI exits with it."""

import json

import numpy as np
import pytest

from bsrtrack import cli
from bsrtrack.kernels import loop as L
from bsrtrack.kernels import metrics as M
from bsrtrack.scenario import load_scenario
from bsrtrack.simulation import STATUSES, run_status, simulate

SHORT_PLUS = ["simulation.duration=40", "simulation.steady_window=5"]


def _met(ed_ss_max=0.0, end_t=float("nan"), steps=7500):
    met = np.full(M.N_MET, np.nan)
    met[M.M_ED_SS_MAX], met[M.M_DIVERGED_T], met[M.M_STEPS_DONE] = ed_ss_max, end_t, steps
    return met


def test_run_status_rules():
    sim = load_scenario("paper-circle").simulation  # lost_distance 0.15 m, window 30 s
    assert run_status(L.OUTCOME_COMPLETED, _met(0.15), sim) == (
        "tracking", "tracking: e_d <= 0.15 m over the final 30 s (lost_distance 0.15 m)")
    assert run_status(L.OUTCOME_COMPLETED, _met(0.1500001), sim) == (
        "lost", "lost: e_d up to 0.1500001 m over the final 30 s (lost_distance 0.15 m)")
    assert run_status(L.OUTCOME_NONFINITE, _met(end_t=12.345), sim) == (
        "diverged", "diverged at t = 12.35 s (non-finite state)")
    assert run_status(L.OUTCOME_OUT_OF_BOUNDS, _met(end_t=3.0), sim) == (
        "diverged", "diverged at t = 3.00 s (beyond simulation.diverge_distance = 50 m from "
        "the reference or faster than simulation.diverge_speed = 10 m/s or rad/s)")
    assert run_status(L.OUTCOME_CONTROLLER_ERROR, _met(steps=5), sim, "ValueError: no") == (
        "failed", "controller failed at step 5: ValueError: no")
    assert run_status(L.OUTCOME_CONTROLLER_ERROR, _met(steps=0), sim) == (
        "failed", "controller failed at step 0: unknown controller type code")


def test_tracking_run_is_a_success():
    # The shipped (tuned) ADRC+ from the paper's start pose is within 2 cm
    # over the last 5 s of 40 s (19.5 mm), well inside 0.15 m.
    res = simulate(load_scenario("adrc-plus-straight", SHORT_PLUS))
    assert res.status == "tracking" and res.success
    assert res.metrics["ed_ss_max"] < 0.025
    assert res.metrics["converged"]


def test_lost_is_finished_but_not_a_success():
    # As printed the framework settles 0.53 m off the line (README table).
    res = simulate(load_scenario("paper-straight-as-printed"))
    assert res.status == "lost" and not res.success
    assert res.metrics["steps_done"] == 7500
    assert res.message == (f"lost: e_d up to {res.metrics['ed_ss_max']:.4g} m over the final "
                           "30 s (lost_distance 0.15 m)")


def test_lost_distance_moves_the_boundary():
    sc = ["simulation.lost_distance=1.0"]
    assert simulate(load_scenario("paper-straight-as-printed", sc)).status == "tracking"


def test_wrong_sign_b0_diverges():
    # The case: wrong-sign b0 drifted 157 m off the path and "succeeded"
    # (inside the old fixed 1000 m box); now 50 m from the reference ends it.
    sc = load_scenario("paper-straight", ["controller.x.b0=-0.24", "controller.y.b0=-0.24"])
    res = simulate(sc)
    assert res.status == "diverged" and not res.success
    assert res.message.startswith("diverged at t = ")
    assert 49.0 < res.metrics["ed_final"] <= 50.0  # the last period done, inside the bound


def test_tracking_far_from_the_origin_is_tracking():
    # The case: a reference 950 m from the origin was flagged diverged
    # (fixed box); divergence is now measured from the reference.
    sc = load_scenario("adrc-plus-straight", SHORT_PLUS + [
        "trajectory.start=[950.0, 0.0]", "initial.pose=[951.0, -1.0, 0.785]"])
    res = simulate(sc)
    assert res.status == "tracking", res.message
    assert res["x"][-1] > 950.0


def test_controller_error_is_failed_with_its_message():
    class Broken:
        def reset(self, pose, reference):
            pass

        def step(self, t, pose, reference):
            if t > 0.1:
                raise RuntimeError("sensor timeout")
            return [1.0] * 4

    res = simulate(load_scenario("paper-circle", ["simulation.duration=1"]), controller=Broken())
    assert res.status == "failed" and not res.success
    assert res.message == "controller failed at step 6: RuntimeError: sensor timeout"


class _Returns:
    """A controller that returns ``forces`` from ``t_bad`` on (or raises ``exc``)."""

    def __init__(self, forces, t_bad=0.1, exc=None):
        self.forces, self.t_bad, self.exc = forces, t_bad, exc

    def reset(self, pose, reference):
        pass

    def step(self, t, pose, reference):
        if t > self.t_bad:
            if self.exc:
                raise self.exc
            return self.forces
        return [1.0] * 4


@pytest.mark.parametrize("ctrl,message", [
    # NaN forces were applied to the plant: "diverged (non-finite state)".
    (_Returns([float("nan"), 1.0, 1.0, 1.0]),
     "controller failed at step 6: ValueError: step() returned non-finite forces "
     "[nan, 1.0, 1.0, 1.0]"),
    # A multi-line exception made a multi-line status message.
    (_Returns(None, exc=RuntimeError("sensor timeout\n  at camera 2")),
     "controller failed at step 6: RuntimeError: sensor timeout at camera 2"),
])
def test_a_controller_fault_is_failed_on_one_line(ctrl, message):
    res = simulate(load_scenario("paper-circle", ["simulation.duration=1"]), controller=ctrl)
    assert (res.status, res.message) == ("failed", message)


def test_check_controller_names_a_failure_at_the_first_step():
    # It raised numpy's "zero-size array to reduction operation minimum".
    from bsrtrack.checks import ControllerCheckError, check_controller
    with pytest.raises(ControllerCheckError, match=r"^the controller raised an error: controller "
                       r"failed at step 0: ValueError: step\(\) returned \(3,\) forces, not 4$"):
        check_controller(_Returns([1.0] * 3, t_bad=-1.0), duration=1.0)


def test_batch_rows_carry_status_and_message():
    from bsrtrack import simulate_batch
    sc = load_scenario("paper-straight", ["simulation.duration=20"])
    b = simulate_batch(sc, 2, {"controller.x.b0": [0.24, -0.24], "controller.y.b0": [0.24, -0.24]})
    assert list(b.status) == ["lost", "diverged"]
    assert b.message[1].startswith("diverged at t = ")
    assert list(b.success) == [False, False]
    assert b.to_pandas()["status"].tolist() == ["lost", "diverged"]


def test_every_status_is_known():
    assert STATUSES == ("tracking", "lost", "diverged", "failed")
    with pytest.raises(ValueError, match="status must be one of"):
        type(simulate(load_scenario("paper-circle", ["simulation.duration=1"])))(
            None, None, {}, "fine", "")


def _cli(capsys, *argv):
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("preset,overrides,status,code", [
    ("adrc-plus-straight", SHORT_PLUS, "tracking", 0),
    ("paper-straight-as-printed", ["simulation.duration=40"], "lost", 3),
    ("paper-straight", ["controller.x.b0=-0.24", "controller.y.b0=-0.24",
                        "thrusters.f_min=-1e9", "thrusters.f_max=1e9"], "diverged", 1),
])
def test_cli_exit_status_follows_the_run_status(capsys, tmp_path, preset, overrides, status,
                                                 code):
    argv = ["run", preset, "--out", str(tmp_path / "r"), "--no-figures"]
    for o in overrides:
        argv += ["--set", o]
    got, out, _ = _cli(capsys, *argv)
    assert got == code
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["status"] == status
    assert summary["scenarios"][preset]["status"] == status
    assert summary["success"] == (status == "tracking")
    assert f"{preset}: {status}" in out or f"{preset}: diverged" in out


def test_status_at_the_boundaries_of_a_real_run():
    sc = load_scenario("paper-circle-as-printed", ["simulation.duration=10"])
    base = simulate(sc)
    ed = base.metrics["ed_ss_max"]
    # e_d exactly lost_distance is tracking ("at most"); one ulp below it, lost.
    at = simulate(load_scenario("paper-circle-as-printed",
                                ["simulation.duration=10", f"simulation.lost_distance={ed!r}"]))
    below = simulate(load_scenario("paper-circle-as-printed", [
        "simulation.duration=10", f"simulation.lost_distance={float(np.nextafter(ed, 0))!r}"]))
    assert (at.status, below.status) == ("tracking", "lost")
    # A run that leaves diverge_distance in its very last period is diverged,
    # with every row kept.  The state after the last period (row 500 of a
    # run one period longer) against the reference of that period (row 499).
    longer = simulate(load_scenario("paper-circle-as-printed", ["simulation.duration=10.02"]))
    d_end = float(np.hypot(longer["x"][500] - longer["xr"][499],
                           longer["y"][500] - longer["yr"][499]))
    for factor, status in ((1 - 1e-9, "diverged"), (1 + 1e-9, "lost")):
        res = simulate(load_scenario("paper-circle-as-printed", [
            "simulation.duration=10", f"simulation.diverge_distance={d_end * factor!r}"]))
        assert res.status == status and res.trace.shape[0] == 500
        assert res.metrics["steps_done"] == 500
    assert res.message.startswith("lost: e_d up to")
