"""Kernel families: the paper's ADRC runs `adrc_paper`, ADRC+ `adrc_track`.

`adrc_configure` marks a packed ADRC vector with ``G_PLUS`` (any ADRC+
switch on); `adrc_step` then runs the lean `adrc_paper` for the paper's
framework.  Its claim is exactness: for every configuration it is chosen for,
forcing the full `adrc_track` instead gives the same trace bit for bit.
"""

import numpy as np
import pytest

import bsrtrack as bt
from bsrtrack.kernels import loop as L
from bsrtrack.kernels import tracking as T
from bsrtrack.simulation import scenario_vectors

PAPER = ["paper-circle", "paper-straight", "paper-circle-los", "paper-straight-los",
         "paper-circle-as-printed", "paper-straight-as-printed", "tuned-adrc"]
PLUS = ["adrc-plus-circle", "adrc-plus-straight", "tuned-adrc-plus"]
# Paper-framework options `adrc_paper` handles itself (not ADRC+ switches).
VARIANTS = [[], ["controller.eso=\"textbook\""], ["controller.eso=\"euler\""],
            ["controller.feedforward=true"], ["controller.sideslip=true",
                                              "controller.yaw_reference=\"los\""],
            ["controller.eso_input=\"commanded\""], ["controller.td_init=\"reference\""]]


def _trace(v, cp):
    n = int(v.sim[L.SP_N_STEPS])
    rec, met = np.empty((n, L.N_TRACE)), np.zeros(L.N_MET)
    code = L.run_closed_loop(v.x0, v.plant, v.thrusters, v.disturbance, v.camera, v.propellers,
                             v.reference, cp, v.sim, v.seed, rec, met)
    return code, rec, met


@pytest.mark.parametrize("name", PAPER + PLUS)
def test_family_of_shipped_scenarios(name):
    cp = scenario_vectors(bt.load_scenario(name), 0).controller
    assert cp[T.G_PLUS] == (1.0 if name in PLUS else 0.0)


@pytest.mark.parametrize("extra", VARIANTS, ids=lambda e: ",".join(e) or "default")
def test_paper_kernel_equals_full_kernel_bit_for_bit(extra):
    sc = bt.load_scenario("paper-circle", ["simulation.duration=20", *extra])
    v = scenario_vectors(sc, 1)
    assert v.controller[T.G_PLUS] == 0.0
    full = v.controller.copy()
    full[T.G_PLUS] = 1.0  # force `adrc_track`: no switch is on, so it must agree
    lean_run, full_run = _trace(v, v.controller), _trace(v, full)
    assert lean_run[0] == full_run[0] == L.OUTCOME_COMPLETED
    np.testing.assert_array_equal(lean_run[1], full_run[1])
    np.testing.assert_array_equal(lean_run[2], full_run[2])


def test_every_switch_marks_plus_and_settings_alone_do_not():
    cp = scenario_vectors(bt.load_scenario("paper-circle"), 0).controller.copy()
    assert len(T._PLUS_SWITCHES) >= 15
    for i in T._PLUS_SWITCHES:
        c = cp.copy()
        c[i] = 0.5
        T.adrc_configure(c)
        assert c[T.G_PLUS] == 1.0, T.ADRC_PARAMS.names[i]
    c = cp.copy()
    for name in T._PLUS_SETTINGS:
        c[T.ADRC_PARAMS[name]] = 0.37  # a mechanism's setting with its switch off
    T.adrc_configure(c)
    assert c[T.G_PLUS] == 0.0
