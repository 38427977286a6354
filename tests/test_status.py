"""Every run ends with a status; the CLI exits with it."""

import json

import pytest

from bsrtrack import cli
from bsrtrack.scenario import load_scenario
from bsrtrack.simulation import STATUSES, run_status, simulate

SHORT_PLUS = ["simulation.duration=40", "simulation.steady_window=5"]


def test_run_status_rules():
    sim = load_scenario("paper-circle").simulation  # lost_distance 0.15 m, window 30 s
    assert run_status(True, 0.15, None, sim) == (
        "tracking", "tracking: e_d <= 0.15 m over the final 30 s (lost_distance 0.15 m)")
    assert run_status(True, 0.1500001, None, sim) == (
        "lost", "lost: e_d up to 0.15 m over the final 30 s (lost_distance 0.15 m)")
    assert run_status(False, None, 12.345, sim) == (
        "diverged", "diverged at t = 12.35 s (non-finite or absurd state)")
    assert run_status(True, 0.0, None, sim, error="solver said no") == (
        "failed", "failed: solver said no")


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


def test_wrong_sign_b0_is_not_a_success():
    # The case: wrong-sign b0 ends far off the path but used to "succeed".
    sc = load_scenario("paper-straight", ["controller.x.b0=-0.24", "controller.y.b0=-0.24"])
    res = simulate(sc)
    assert res.status in ("lost", "diverged") and not res.success
    assert res.metrics["ed_final"] > 1.0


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
