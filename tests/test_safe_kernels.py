"""Public building blocks refuse garbage with a ValueError; nothing crashes."""

import math

import numpy as np
import pytest
from numpy.testing import assert_array_equal

import bsrtrack as bt
from bsrtrack import ADRCController
from bsrtrack.adrc import LinearESO, TrackingDifferentiator, fal, fhan, pd_law
from bsrtrack.baselines import PIDConfig, SMCConfig
from bsrtrack.controller import ADRCConfig, ADRCPlusConfig, reference_row
from bsrtrack.errors import InputError
from bsrtrack.kernels.reference import AXR, AYR, PSIR, RR, VXR, VYR
from bsrtrack.model import rhs, rk4
from bsrtrack.thrusters import ThrusterParams, allocate, allocate_report, wrench

INF = float("inf")
NAN = float("nan")


@pytest.mark.parametrize("call,message", [
    (lambda: rk4([1.0], (0.1, 0, 0), 0.01),
     "x must be 6 numbers [x, y, psi, u, v, r], got shape (1,): [1.0]"),
    (lambda: rk4(np.zeros(6), (0.1, 0), 0.01),
     "tau must be 3 numbers [tau_u, tau_v, tau_r], got shape (2,): (0.1, 0)"),
    (lambda: rk4(np.zeros(6), (0.1, 0, 0), NAN), "dt must be finite, got nan"),
    (lambda: rk4(np.zeros(6), (0.1, 0, 0), 0.01, current=(0.0,)),
     "current must be 2 numbers [vcx, vcy], got shape (1,): (0.0,)"),
    (lambda: rhs([1, 2], [0]), "x must be 6 numbers [x, y, psi, u, v, r], got shape (2,): [1, 2]"),
    (lambda: rhs([0, 0, 0, INF, 0, 0], [0, 0, 0]), "x must be finite, got [0, 0, 0, inf, 0, 0]"),
    (lambda: rhs(np.zeros(6), np.zeros(3), params="table I"),
     "params must be a BSRParams, got str"),
    (lambda: wrench([]), "forces must be 4 numbers [f1, f2, f3, f4], got shape (0,): []"),
    (lambda: wrench([1, 1, 1, "a"]), "forces must be 4 numbers [f1, f2, f3, f4], got [1, 1, 1, 'a']"),
    (lambda: wrench([1, 1, 1, 1], a=0.0), "a must be > 0 m, got 0.0"),
    (lambda: allocate(NAN, 0.0), "tau_u must be a number, not NaN, got nan"),
    (lambda: allocate_report(0.0, "x"), "tau_r must be a number, got 'x'"),
    (lambda: fhan(0.0, NAN, 2.0, 0.3), "x2 must be finite, got nan"),
    (lambda: fhan(0.0, 0.0, 2.0, 0.0), "h0 must be > 0, got 0.0"),
    (lambda: fal(1.0, 0.5, -1.0), "delta must be > 0, got -1.0"),
    (lambda: pd_law(INF, 0.0, 1.0, 1.0), "e1 must be finite, got inf"),
    (lambda: TrackingDifferentiator(2.0, 0.3, 0.02).update(NAN), "v must be finite, got nan"),
    (lambda: LinearESO(8.0, 0.24, 0.02).update(0.0, INF), "u must be finite, got inf"),
])
def test_public_blocks_raise_a_clear_value_error(call, message):
    with pytest.raises(ValueError) as exc:
        call()
    assert isinstance(exc.value, InputError)
    assert str(exc.value) == message


def test_rk4_of_a_short_state_many_times_does_not_crash():
    # Used to read past the end of a 1-element array until SIGSEGV.
    for _ in range(10_000):
        with pytest.raises(InputError):
            rk4([1.0], (0.1, 0, 0), 0.01)


def test_allocator_saturates_infinite_and_huge_demands():
    p = ThrusterParams()
    # Pure surge at the limit: f = f_s -+ c on the pairs (eq. 6 with c = 1 N).
    assert_array_equal(allocate(INF, 0.0), [0.0, 2.0, 2.0, 0.0])
    assert_array_equal(allocate(-INF, 0.0), [2.0, 0.0, 0.0, 2.0])
    assert_array_equal(allocate(0.0, 2e307), [0.0, 2.0, 0.0, 2.0])
    rep = allocate_report(INF, 0.0, p)
    assert rep.scale == 0.0 and rep.saturated and rep.tau_u == 4.0 and rep.tau_r == 0.0
    # A huge finite demand keeps its direction: tau_u : tau_r/a = 1 : 1.
    f = allocate(1e308, 0.0275 * 1e308)
    tu, tr = wrench(f)
    assert abs(tu) + abs(tr / 0.0275) == pytest.approx(4.0, rel=1e-12)
    assert tu == pytest.approx(tr / 0.0275, rel=1e-12)


def test_allocator_random_extreme_demands_are_never_nan():
    rng = np.random.default_rng(0)
    n = 100_000
    mags = 10.0 ** rng.uniform(-3, 308, (n, 2)) * rng.choice([-1.0, 1.0], (n, 2))
    mags[rng.random(n) < 0.05, 0] = INF
    mags[rng.random(n) < 0.05, 1] = -INF
    out = np.array([allocate(tu, tr) for tu, tr in mags])
    assert np.isfinite(out).all()
    assert out.min() >= 0.0 and out.max() <= 2.0


def _ctrl():
    sc = bt.load_scenario("adrc-plus-circle")
    return sc, ADRCController(sc.controller, sc.thrusters, period=sc.simulation.period)


@pytest.mark.parametrize("pose,ref,message", [
    ((NAN, 0.0, 0.0), None, "pose must be finite, got (nan, 0.0, 0.0)"),
    ((0.0, 0.0, INF), None, "pose must be finite, got (0.0, 0.0, inf)"),
    ((0.0, 0.0), None, "pose must be 3 numbers (x, y, psi), got (0.0, 0.0)"),
    ((0.0, 0.0, 0.0), "nan-ref", "reference must be finite, got"),
    ((0.0, 0.0, 0.0), (1.0, 2.0, 3.0), "reference must have 2, 4, 6 or 8 numbers, got 3"),
    ((0.0, 0.0, 0.0), (1.0, 2.0, 0.1, 0.1),
     "ADRCPlusConfig uses the reference acceleration: give at least "
     "(xr, yr, vxr, vyr, axr, ayr) or a full row of 8, got 4 numbers"),
])
def test_bad_sample_is_refused_and_the_state_is_untouched(pose, ref, message):
    sc, ctrl = _ctrl()
    good = sc.trajectory.table(np.arange(60) * 0.02)
    twin = _ctrl()[1]
    for k in range(30):
        p = (0.01 * k, -0.02 * k, 0.3)
        ctrl.step(k * 0.02, p, good[k])
        twin.step(k * 0.02, p, good[k])
    before = ctrl.state.copy()
    bad_ref = good[30].copy()
    bad_ref[3] = NAN
    with pytest.raises(InputError) as exc:
        ctrl.step(0.6, pose, bad_ref if ref == "nan-ref" else (good[30] if ref is None else ref))
    assert str(exc.value).startswith(message)
    assert_array_equal(ctrl.state, before)
    # The next good samples continue exactly as if the bad one never came.
    for k in range(30, 60):
        p = (0.01 * k, -0.02 * k, 0.3)
        assert_array_equal(ctrl.step(k * 0.02, p, good[k]), twin.step(k * 0.02, p, good[k]))


def test_short_reference_derives_heading_and_rate():
    # Circle of radius 1 at omega 0.5: v = (-0.5 sin, 0.5 cos), a = -0.25 (cos, sin).
    th = 0.7
    row = reference_row((math.cos(th), math.sin(th), -0.5 * math.sin(th), 0.5 * math.cos(th),
                         -0.25 * math.cos(th), -0.25 * math.sin(th)))
    assert row[PSIR] == pytest.approx(th + math.pi / 2)
    assert row[RR] == pytest.approx(0.5)  # (vx ay - vy ax) / |v|^2 = 0.125 / 0.25
    row = reference_row((1.0, 2.0, 0.0, 0.3))
    assert row[PSIR] == pytest.approx(math.pi / 2) and row[RR] == 0.0
    assert row[AXR] == row[AYR] == 0.0 and row[VYR] == 0.3 and row[VXR] == 0.0
    # At rest: heading 0 and rate 0, never NaN.
    row = reference_row((1.0, 2.0))
    assert row[PSIR] == 0.0 and row[RR] == 0.0


def test_six_number_reference_tracks_like_the_full_row():
    # The case: ADRC+ with the 6-number form lost the R = 1 m circle
    # (411 mm) while the full row tracks it to 0.34 mm (no disturbance, the
    # shipped tuned gains).
    sc = bt.load_scenario("adrc-plus-circle", ["disturbance.kind=none"])

    class Short:
        def __init__(self, n):
            self.n = n
            self.c = ADRCController(sc.controller, sc.thrusters, period=sc.simulation.period)

        def reset(self, pose, ref):
            self.c.reset(pose, ref[:self.n])

        def step(self, t, pose, ref):
            return self.c.step(t, pose, ref[:self.n])

    full, six = bt.simulate(sc, controller=Short(8)), bt.simulate(sc, controller=Short(6))
    assert full.metrics["ed_ss"] < 0.0005  # measured 0.00034 m
    assert six.metrics["ed_ss"] == pytest.approx(full.metrics["ed_ss"], rel=1e-9)
    assert six.status == full.status == "tracking"


def test_reference_sizes_per_controller():
    assert bt.load_scenario("adrc-plus-circle").controller.reference_size == 6
    assert bt.load_scenario("paper-circle-los").controller.reference_size == 4
    assert bt.load_scenario("paper-circle").controller.reference_size == 2
    assert bt.PIDConfig().reference_size == 4 and bt.SMCConfig().reference_size == 6
    ctrl = ADRCController(bt.load_scenario("paper-circle").controller)
    ctrl.step(0.0, (0.0, 0.0, 0.0), (1.0, 1.0))  # the azimuth ADRC needs positions only


@pytest.mark.parametrize("config", [ADRCConfig(), ADRCConfig(eso="euler"), ADRCConfig(eso="textbook"),
                                    ADRCPlusConfig(), PIDConfig(), SMCConfig()],
                         ids=["adrc-zoh", "adrc-euler", "adrc-textbook", "adrc-plus", "pid", "smc"])
@pytest.mark.parametrize("slot,value", [("x", NAN), ("psi", -INF), ("x", 1e308), ("y", 1e308),
                                        ("vxr", NAN)])
def test_every_compiled_controller_skips_a_bad_sample(config, slot, value):
    # A 1e308 m pose is finite but overflows the ESO / PID / SMC state (it
    # used to return NaN forces, or poison the state for good): refused too.
    traj = bt.load_scenario("paper-circle").trajectory
    good = traj.table(np.arange(40) * 0.02)
    ctrl, twin = config.make(period=0.02), config.make(period=0.02)
    for k in range(20):
        p = (math.cos(0.1 * k), math.sin(0.1 * k), 0.3)
        ctrl.step(k * 0.02, p, good[k])
        twin.step(k * 0.02, p, good[k])
    pose, ref = [0.9, 0.4, 0.3], good[20].copy()
    if slot in ("x", "y", "psi"):
        pose["x y psi".split().index(slot)] = value
    else:
        ref[{"xr": 0, "vxr": 2}[slot]] = value
    state, output = ctrl.state.copy(), ctrl.output.copy()
    with pytest.raises(InputError, match="must be finite|overflow the controller's state"):
        ctrl.step(0.4, tuple(pose), ref)
    assert_array_equal(ctrl.state, state)
    assert_array_equal(ctrl.output, output)
    for k in range(20, 40):
        p = (math.cos(0.1 * k), math.sin(0.1 * k), 0.3)
        assert_array_equal(ctrl.step(k * 0.02, p, good[k]), twin.step(k * 0.02, p, good[k]))


def test_a_refused_first_sample_resets_on_the_next():
    ctrl, twin = ADRCConfig().make(period=0.02), ADRCConfig().make(period=0.02)
    with pytest.raises(InputError, match="overflow the controller's state"):
        ctrl.step(0.0, (1e308, 0.0, 0.0), (0.0, 0.0))
    assert_array_equal(ctrl.step(0.0, (0.1, 0.2, 0.3), (0.0, 0.0)),
                       twin.step(0.0, (0.1, 0.2, 0.3), (0.0, 0.0)))


@pytest.mark.parametrize("call,message", [
    # Finite arguments whose result overflows float64 (they returned NaN or inf).
    (lambda: fhan(0.0, 0.0, 1.0, 1e-320), "fhan overflows float64 (result nan)"),
    (lambda: pd_law(0.0, 1e308, 0.0, 1e308), "pd_law overflows float64 (result inf)"),
    (lambda: wrench([1e308, 1.0, 1.0, 1.0], 1e308), "wrench overflows float64"),
    (lambda: rk4([0, 0, 0, 1e308, 0, 0], [0, 0, 0], 1.0), "rk4 overflows float64 (result"),
    (lambda: rhs([0, 0, 0, 1e308, 1e308, 1e308], [1e308, 0, 0]), "rhs overflows float64"),
    # A Python int beyond float64 is not a finite parameter (it raised OverflowError).
    (lambda: ThrusterParams(a=10**400), "ThrusterParams.a must be a finite number > 0, got 1000"),
])
def test_overflowing_arguments_raise_a_value_error(call, message):
    with pytest.raises(InputError if "overflows" in message else ValueError) as exc:
        call()
    assert str(exc.value).startswith(message)


def test_observer_and_differentiator_refuse_an_overflowing_update():
    eso, td = LinearESO(8.0, 0.24, 0.02, "zoh"), TrackingDifferentiator(2.0, 0.3, 0.02)
    eso.update(1.0, 0.5)
    td.update(1.0)
    z, v = eso.z, (td.v1, td.v2)
    with pytest.raises(InputError, match="^LinearESO.update overflows float64"):
        eso.update(1e308, 0.0)
    with pytest.raises(InputError, match="^TrackingDifferentiator.update overflows float64"):
        td.update(1e308)
    assert eso.z == z and (td.v1, td.v2) == v


def test_allocate_takes_an_integer_moment_arm():
    # `a` as a Python int beyond int64 reached a numba kernel untyped (TypingError).
    assert_array_equal(allocate(1.0, 0.0, 2**70, 1.0, 0.0, 2.0), [0.75, 1.25, 1.25, 0.75])
