"""Scenario files and references that users get wrong: one true line each."""

import os

import pytest

import bsrtrack as bt
from bsrtrack.errors import ConfigError


def test_huge_omega_is_a_non_finite_reference():
    with pytest.raises(ConfigError, match="trajectory gives a non-finite reference at t = "):
        bt.load_scenario("paper-circle", ["trajectory.omega=1e300"])
    bt.load_scenario("paper-circle", ["trajectory.omega=0.5"])  # a real one is fine


def test_a_bom_is_not_a_toml_error(tmp_path):
    text = bt.load_scenario("paper-circle").to_toml()
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + text.encode())
    assert bt.load_scenario(path).to_dict() == bt.load_scenario("paper-circle").to_dict()


def test_paths_that_are_not_scenario_files(tmp_path, capsys):
    from bsrtrack.cli import main
    (tmp_path / "d.toml").mkdir()
    os.mkfifo(tmp_path / "f.toml")
    (tmp_path / "loop.toml").symlink_to(tmp_path / "loop.toml")
    cases = {"a" * 300 + ".toml": "File name too long", str(tmp_path / "d.toml"): "is a folder",
             str(tmp_path / "loop.toml"): "Too many levels of symbolic links",
             str(tmp_path / "f.toml"): "is not a regular file",
             str(tmp_path / "none.toml"): "does not exist"}
    for arg, want in cases.items():
        assert main(["run", arg]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and want in err, err


def _csv_scenario(path):
    from bsrtrack.scenario import scenario_from_dict
    d = bt.load_scenario("paper-circle").to_dict()
    d["trajectory"] = {"kind": "csv", "path": str(path)}
    return scenario_from_dict(d)


def test_csv_trajectory_with_an_overlong_field_or_a_bom(tmp_path):
    import numpy as np
    path = tmp_path / "t.csv"
    path.write_text("t,x,y\n0,0,0\n1," + "1" * 200_000 + ",0\n")
    with pytest.raises(ConfigError, match="not a CSV of numbers .*field larger than field limit"):
        _csv_scenario(path)
    path.write_bytes(b"\xef\xbb\xbft,x,y\n0,0,0\n100,1,0\n200,2,0\n")
    assert _csv_scenario(path).trajectory.table(np.array([50.0]))[0][0] == pytest.approx(0.5)
