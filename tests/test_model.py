"""Eq. 1-4 and 9-18 against hand-derived values; RK4's order."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from bsrtrack import BSRParams, ConfigError
from bsrtrack.model import rhs, rk4

X = np.array([1.0, 2.0, 0.5, 0.2, 0.1, 0.3])
TAU = np.array([0.5, 0.02, 0.01])


def test_rhs_hand_values_table_one():
    # Worked by hand with Table I (m11 = m22 = m33 = 4, d = 0.14, 8, 0.24):
    # x' = 0.8775826*0.2 - 0.4794255*0.1 = 0.1275740, y' = sin(.5) 0.2 + cos(.5) 0.1, psi' = r,
    # u' = (0.5 + 4*0.1*0.3 - 0.14*0.2)/4 = 0.148
    # v' = (0.02 - 4*0.2*0.3 - 8*0.1)/4 = -0.255
    # r' = (0.01 - 0 - 0.24*0.3)/4 = -0.0155
    expected = [0.1275740, 0.1836433, 0.3, 0.148, -0.255, -0.0155]
    assert_allclose(rhs(X, TAU), expected, atol=5e-8)


def test_rhs_munk_moment_with_unequal_masses():
    # m11 = 5, m22 = 3: r' = (0.01 - (3 - 5)*0.2*0.1 - 0.072)/4 = -0.0055
    p = BSRParams(m11=5.0, m22=3.0)
    assert rhs(X, TAU, p)[5] == pytest.approx(-0.0055, abs=1e-15)
    # u' = (0.5 + 3*0.1*0.3 - 0.028)/5 = 0.1124 ; v' = (0.02 - 5*0.06 - 0.8)/3 = -0.36
    assert rhs(X, TAU, p)[3] == pytest.approx(0.1124, abs=1e-15)
    assert rhs(X, TAU, p)[4] == pytest.approx(-0.36, abs=1e-15)


def test_kinematics_is_transpose_of_J():
    # nu = J(psi) eta_dot (eq. 3): rotating eta_dot back must give (u, v, r).
    d = rhs(X, TAU)
    psi = X[2]
    J = np.array([[math.cos(psi), math.sin(psi), 0], [-math.sin(psi), math.cos(psi), 0],
                  [0, 0, 1]])
    assert_allclose(J @ d[:3], X[3:], atol=1e-15)


def _second_derivative(state, tau, p, dt=1e-4):
    # Central difference of the inertial velocity along the trajectory.
    def inertial_velocity(s):
        return rhs(s, tau, p)[:3]
    fwd = rk4(state, tau, dt, p)
    back = rk4(state, tau, -dt, p)
    return (inertial_velocity(fwd) - inertial_velocity(back)) / (2 * dt)


@pytest.mark.parametrize("m11,m22", [(4.0, 4.0), (5.0, 3.0)])
def test_position_and_yaw_channel_models_eq_10_15_18(m11, m22):
    p = BSRParams(m11=m11, m22=m22)
    x, y, psi, u, v, r = X
    tu, tdv, tr = 0.3, TAU[1], 0.004
    tdu, tdr = 0.02, 0.006
    tau = np.array([tu + tdu, tdv, tr + tdr])
    d = rhs(X, tau, p)
    xdot, ydot, psidot = d[:3]
    c, s = math.cos(psi), math.sin(psi)
    # Eq. 10 and eq. 15 as printed.
    fx = (-psidot * ydot + c / m11 * (m22 * psidot * v - p.d11 * u + tdu)
          + s / m22 * (m11 * psidot * u + p.d22 * v - tdv))
    fy = (psidot * xdot + s / m11 * (m22 * psidot * v - p.d11 * u + tdu)
          + c / m22 * (-m11 * psidot * u - p.d22 * v + tdv))
    xdd = fx + (1 / m11) * (c * tu)
    ydd = fy + (1 / m11) * (s * tu)
    # Eq. 18 as printed.
    fpsi = -p.d33 / p.m33 * psidot + (m11 - m22) / p.m33 * u * v + tdr / p.m33
    psidd = fpsi + tr / p.m33
    assert_allclose(_second_derivative(X, tau, p), [xdd, ydd, psidd], rtol=1e-6, atol=1e-9)


def test_rk4_observed_order_is_four():
    p = BSRParams()
    x0 = np.array([0.0, 0.0, 0.3, 0.2, 0.05, 0.4])
    tau = np.array([0.2, 0.05, 0.02])
    T = 2.0

    def integrate(dt):
        x = x0.copy()
        for _ in range(int(round(T / dt))):
            x = rk4(x, tau, dt, p)
        return x

    ref = integrate(1e-3)
    errs = [np.max(np.abs(integrate(dt) - ref)) for dt in (0.2, 0.1, 0.05)]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(np.abs(orders - 4.0) < 0.25), orders


def test_damped_free_surge_decays_exponentially():
    # u' = -d11/m11 u with nothing else moving: u(t) = u0 exp(-d11 t / m11).
    p = BSRParams()
    x = np.array([0.0, 0.0, 0.0, 0.2, 0.0, 0.0])
    for _ in range(100):
        x = rk4(x, np.zeros(3), 0.1, p)
    assert x[3] == pytest.approx(0.2 * math.exp(-0.14 * 10 / 4), rel=1e-9)


@pytest.mark.parametrize("field", ["m11", "m22", "m33", "d11", "d22", "d33"])
def test_params_reject_nonpositive(field):
    with pytest.raises(ConfigError, match=field):
        BSRParams(**{field: -1.0})
