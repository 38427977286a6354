"""Thrust allocation, eq. 5-8: hand values and properties."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from bsrtrack import ConfigError, ThrusterParams
from bsrtrack.thrusters import allocate, allocate_report, wrench


def test_eq6_hand_value_feasible():
    # tau_u = 0.4 N, tau_r/a = 0.4: tau_u/4 = 0.1 and tau_r/(4a) = 0.1.
    f = allocate(0.4, 0.4 * 0.0275)
    assert_allclose(f, [0.8, 1.2, 1.0, 1.0], atol=1e-15)
    assert_allclose(wrench(f), (0.4, 0.011), atol=1e-15)


def test_zero_demand_gives_static_force():
    assert_allclose(allocate(0.0, 0.0), [1.0] * 4)


def test_eq8_scaling_hand_value():
    # |tau_u| = 6 > 4 f_static: scaled by 4/6 onto the boundary.
    rep = allocate_report(6.0, 0.0)
    assert rep.scale == pytest.approx(4 / 6)
    assert rep.saturated
    assert_allclose(rep.forces, [0.0, 2.0, 2.0, 0.0], atol=1e-15)
    assert rep.tau_u == pytest.approx(4.0)


def test_asymmetric_bounds():
    # f_min = 0.5 leaves only 0.5 N below f_static, so the margin is 0.5 N,
    # not f_static: a surge demand of 4 N is halved (eq. 8 alone would allow it
    # and push f1 to 0 < f_min).
    p = ThrusterParams(f_static=1.0, f_min=0.5, f_max=2.0)
    rep = allocate_report(4.0, 0.0, p)
    assert rep.scale == pytest.approx(0.5)
    assert_allclose(rep.forces, [0.5, 1.5, 1.5, 0.5], atol=1e-15)
    assert p.surge_limit == pytest.approx(2.0)


def test_limits_as_printed():
    p = ThrusterParams()
    assert p.surge_limit == 4.0
    assert p.yaw_limit == pytest.approx(0.11)


@pytest.mark.parametrize("kw", [dict(f_max=1.0), dict(f_max=0.5), dict(f_min=1.0),
                                dict(a=0.0), dict(f_static=float("nan"))])
def test_invalid_params(kw):
    with pytest.raises(ConfigError):
        ThrusterParams(**kw)


bounds = st.tuples(
    st.floats(0.01, 1.0),  # a
    st.floats(-2.0, 2.0),  # f_min
    st.floats(0.05, 3.0),  # f_static - f_min
    st.floats(0.05, 3.0),  # f_max - f_static
).map(lambda b: ThrusterParams(a=b[0], f_min=b[1], f_static=b[1] + b[2],
                               f_max=b[1] + b[2] + b[3]))
demand = st.floats(-50.0, 50.0)


@settings(max_examples=300, deadline=None)
@given(p=bounds, tu=demand, tr=demand)
def test_forces_always_within_bounds(p, tu, tr):
    f = allocate_report(tu, tr, p).forces
    assert np.all(f >= p.f_min) and np.all(f <= p.f_max)


def _margin(p):
    return 4.0 * min(p.f_max - p.f_static, p.f_static - p.f_min)


@settings(max_examples=300, deadline=None)
@given(p=bounds, x=st.floats(-1.0, 1.0), frac=st.floats(0.0, 0.999))
def test_feasible_demand_met_exactly(p, x, frac):
    # A point strictly inside |tau_u| + |tau_r / a| <= 4c.
    total = frac * _margin(p)
    tu = x * total
    tr = math.copysign(total - abs(tu), -x) * p.a
    rep = allocate_report(tu, tr, p)
    assert rep.scale == 1.0
    assert rep.tau_u == pytest.approx(tu, abs=1e-12)
    assert rep.tau_r == pytest.approx(tr, abs=1e-12)


@settings(max_examples=300, deadline=None)
@given(p=bounds, tu=demand, tr=demand)
def test_scaled_demand_keeps_direction_and_lands_on_boundary(p, tu, tr):
    need = abs(tu) + abs(tr / p.a)
    assume(need > _margin(p) * 1.001)
    rep = allocate_report(tu, tr, p)
    assert rep.scale < 1.0
    got = np.array([rep.tau_u, rep.tau_r / p.a])
    want = np.array([tu, tr / p.a])
    # Same direction: parallel with a positive factor, equal to the scale.
    assert_allclose(got, rep.scale * want, rtol=1e-9, atol=1e-9)
    assert abs(got[0]) + abs(got[1]) == pytest.approx(_margin(p), rel=1e-9)
