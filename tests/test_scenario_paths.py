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
    cases = {"a" * 300 + ".toml": "File name too long", str(tmp_path / "d.toml"): "is a folder",
             str(tmp_path / "f.toml"): "is not a regular file",
             str(tmp_path / "none.toml"): "does not exist"}
    for arg, want in cases.items():
        assert main(["run", arg]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and want in err, err
