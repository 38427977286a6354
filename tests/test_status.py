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
        "lost", "lost: e_d up to 0.15 m over the final 30 s (lost_distance 0.15 m)")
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
    # ADRC+ reaches e_d < 0.1 m after 17.6 s (docs/adrc-plus.md), so the last
    # 5 s of 40 s are well inside 0.15 m.
    res = simulate(load_scenario("adrc-plus-straight", SHORT_PLUS))
    assert res.status == "tracking" and res.success
    assert res.metrics["ed_ss_max"] < 0.01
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
