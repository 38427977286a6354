"""Scenarios, overrides, and the CLI's answers to users' mistakes."""

import json
import subprocess
import sys

import pytest

from bsrtrack import ConfigError, list_scenarios, load_scenario
from bsrtrack.cli import main

REQUIRED = {"paper-straight-as-printed", "paper-circle-as-printed", "paper-straight",
            "paper-circle"}


def test_shipped_scenarios_load():
    assert REQUIRED <= set(list_scenarios())
    for name in list_scenarios():
        sc = load_scenario(name)
        assert sc.name == name and sc.description and sc.reading


def test_as_printed_presets_hold_the_printed_values():
    sc = load_scenario("paper-straight-as-printed")
    y = sc.controller.yaw
    assert (y.r0, y.h0, y.kp, y.kd, y.wo, y.b0, y.units) == (
        200.0, 0.5, 25.0, 10.0, 20.0, 16.55, "rad")
    # Table II's h = 0.02 s is the control period, which the TD step follows.
    assert y.h is None and sc.simulation.period == 0.02
    x = sc.controller.x
    assert (x.r0, x.h0, x.kp, x.kd, x.wo, x.b0) == (2.0, 0.3, 4.0, 4.0, 8.0, 0.24)
    assert sc.thrusters.a == 0.0275 and sc.thrusters.f_max == 2.0
    p = sc.plant
    assert (p.m11, p.m22, p.m33, p.d11, p.d22, p.d33) == (4, 4, 4, 0.14, 8, 0.24)
    assert sc.simulation.control_rate == 50.0


def test_override_changes_value():
    sc = load_scenario("paper-circle", ["controller.yaw.kp=0.09", "trajectory.radius=2"])
    assert sc.controller.yaw.kp == 0.09 and sc.trajectory.radius == 2.0


@pytest.mark.parametrize("overrides,match", [
    (["controller.yaw.kp=abc"], "controller.yaw.kp must be a number"),
    (["plant.m11=-4"], "plant.m11 must be a finite number > 0"),
    (["thrusters.f_max=1.0"], "thrusters.f_static must lie strictly between f_min and f_max"),
    (["controller.x.h=0"], "controller.x.h must be"),
    (["controller.yaw.kpp=1"], "unknown key controller.yaw.kpp"),
    (["trajectory.kind=spiral"], "trajectory.kind must be one of"),
    (["nonsense"], "KEY=VALUE"),
])
def test_bad_values_name_the_key(overrides, match):
    with pytest.raises(ConfigError, match=match):
        load_scenario("paper-circle", overrides)


def _run_cli(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("argv,fragment", [
    (["run", "no-such-scenario"], "unknown scenario 'no-such-scenario'"),
    (["run", "paper-circle", "--set", "plant.m11=-1"], "plant.m11"),
    (["run", "paper-circle", "--set", "thrusters.f_max=0.5"], "f_max"),
    (["run", "paper-circle", "--set", "controller.yaw.h=-0.02"], "controller.yaw.h"),
    (["run", "paper-circle", "--set", "controller.yaw.kp=fast"], "must be a number"),
    (["run", "paper-circle", "--set", "controller.bogus=1"], "unknown key controller.bogus"),
    (["frobnicate"], "invalid choice"),
])
def test_cli_user_errors_exit_2_with_one_line(capsys, argv, fragment):
    code, out, err = _run_cli(capsys, *argv)
    assert code == 2
    assert fragment in err
    assert len(err.strip().splitlines()) == 1
    assert "Traceback" not in err


def test_cli_malformed_and_unknown_key_files(capsys, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[plant\nm11 = 4\n")
    code, _, err = _run_cli(capsys, "run", str(bad))
    assert code == 2 and "malformed TOML" in err and len(err.strip().splitlines()) == 1
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("[plant]\nmass = 4\n")
    code, _, err = _run_cli(capsys, "run", str(unknown))
    assert code == 2 and "unknown key plant.mass" in err
    missing = tmp_path / "missing.toml"
    code, _, err = _run_cli(capsys, "run", str(missing))
    assert code == 2 and "does not exist" in err


def test_cli_run_writes_results_and_refuses_to_overwrite(capsys, tmp_path):
    out = tmp_path / "res"
    code, stdout, _ = _run_cli(capsys, "run", "paper-circle", "--out", str(out),
                               "--set", "simulation.duration=40", "--no-figures")
    assert code == 3  # 40 s is too short to converge: status "lost"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scenarios"]["paper-circle"]["duration"] == pytest.approx(40.0)
    assert (out / "trace.parquet").is_file() and (out / "scenario.toml").is_file()
    code, _, err = _run_cli(capsys, "run", "paper-circle", "--out", str(out), "--no-figures")
    assert code == 2 and "--overwrite" in err
    assert not list(out.glob(".*.tmp"))


def test_cli_list(capsys):
    code, out, _ = _run_cli(capsys, "list")
    assert code == 0 and "paper-circle-as-printed" in out


def test_cli_subprocess_error_has_no_traceback(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "bsrtrack", "run", "paper-circle", "--set",
                           "plant.m22=0"], capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1].startswith("bsrtrack: error: plant.m22")
    assert "Traceback" not in proc.stderr
