"""The kernels against an independent plain-Python implementation (bench/baseline.py)."""


import baseline  # bench/baseline.py, on pytest's pythonpath (pyproject.toml)
import numpy as np
import pytest

from bsrtrack import list_scenarios, load_scenario, simulate
from bsrtrack.controller import ADRCConfig


@pytest.mark.parametrize("name", list_scenarios())
def test_kernels_match_plain_python_closed_loop(name):
    sc = load_scenario(name, ["simulation.duration=40"])
    if not isinstance(sc.controller, ADRCConfig):
        pytest.skip("the plain-Python loop implements the ADRC family only")
    states = np.array(baseline.simulate(sc, seed=4))
    res = simulate(sc, seed=4)
    assert states.shape == res.trace[:, 1:7].shape
    assert np.max(np.abs(states - res.trace[:, 1:7])) < 1e-9
