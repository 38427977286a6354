"""The controller contract: every shipped configuration and controller satisfies it, and
`seed_rates` writes the ADRC's rate states (what a failsafe recovery needs) by name."""

import numpy as np
import pytest

from bsrtrack import ADRCConfig, PIDConfig, SMCConfig
from bsrtrack.contract import CompiledController, Controller, ControllerConfig
from bsrtrack.controller import ADRCPlusConfig
from bsrtrack.kernels.tracking import ADRC_STATE
from bsrtrack.nmpc import NMPCConfig
from bsrtrack.trajectories import Circle


@pytest.mark.parametrize("cfg", [ADRCConfig(), ADRCPlusConfig(), PIDConfig(), SMCConfig(),
                                 NMPCConfig(solver="rti")], ids=lambda c: type(c).__name__)
def test_shipped_configs_and_controllers_satisfy_the_contract(cfg):
    assert isinstance(cfg, ControllerConfig) and cfg.compiled
    ctrl = cfg.make(period=0.02, trajectory=Circle())  # the NMPC predicts along it
    assert isinstance(ctrl, Controller) and isinstance(ctrl, CompiledController)
    ctrl.reset((0.0, 0.0, 0.0), (0.1, 0.0, 0.1, 0.0, 0.0, 0.0))
    f = ctrl.step(0.0, (0.0, 0.0, 0.0), (0.1, 0.0, 0.1, 0.0, 0.0, 0.0))
    assert f.shape == (4,) and np.all(np.isfinite(f))


def test_seed_rates_sets_the_adrc_rate_states_by_name():
    ctrl = ADRCConfig().make(period=0.02)
    ctrl.reset((0.0, 0.0, 0.0), (0.0, 0.0))
    before = ctrl.state.copy()
    assert ctrl.seed_rates(0.05, -0.02, 0.01)
    # Read back by field name from the state's table (not by the kernel's offsets).
    got = {n: ctrl.state[ADRC_STATE.names.index(n)] for n in ADRC_STATE.names}
    assert (got["x_z2"], got["y_z2"], got["yaw_z2"]) == (0.05, -0.02, 0.01)
    assert (got["x_v2"], got["y_v2"]) == (0.05, -0.02)
    changed = {ADRC_STATE.names[i] for i in np.flatnonzero(ctrl.state[:len(before)] != before)}
    assert changed <= {"x_z2", "y_z2", "yaw_z2", "x_v2", "y_v2"} and "x_z2" in changed


def test_seed_rates_leaves_other_controllers_alone():
    ctrl = PIDConfig().make(period=0.02)
    ctrl.reset((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0))
    before = ctrl.state.copy()
    assert ctrl.seed_rates(0.05, -0.02, 0.01) is False
    np.testing.assert_array_equal(ctrl.state, before)
