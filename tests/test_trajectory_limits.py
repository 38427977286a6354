"""References and CSV trajectories that users get wrong: one true line each."""

import pytest

import bsrtrack as bt
from bsrtrack.errors import ConfigError


def test_huge_omega_is_a_non_finite_reference():
    with pytest.raises(ConfigError, match="trajectory gives a non-finite reference at t = "):
        bt.load_scenario("paper-circle", ["trajectory.omega=1e300"])
    bt.load_scenario("paper-circle", ["trajectory.omega=0.5"])  # a real one is fine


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
