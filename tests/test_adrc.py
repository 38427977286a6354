"""ADRC blocks: fhan, fal, TD and both ESO discretisations."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from bsrtrack import ConfigError
from bsrtrack.adrc import LinearESO, TrackingDifferentiator, fal, fal_law, fhan, pd_law


def test_fhan_linear_zone_hand_value():
    # d = r0 h0^2 = 0.18; y = x1 + h0 x2 = 0.016 and a = x1 + 2 h0 x2 = 0.022 are
    # inside d, so fhan = -(x1 + 2 h0 x2) / h0^2 = -0.022 / 0.09.
    assert fhan(0.01, 0.02, 2.0, 0.3) == pytest.approx(-0.022 / 0.09, rel=1e-13)


def test_fhan_saturates_at_minus_r0_sign():
    # Far from the origin fhan is bang-bang at -r0 sign(a).
    assert fhan(10.0, 0.0, 2.0, 0.3) == -2.0
    assert fhan(-10.0, 0.0, 2.0, 0.3) == 2.0
    # x1 = -1, x2 = 0: a = -(sqrt(0.18 * 8.18) - 0.18) / 2 = -0.5167 < -d.
    assert fhan(-1.0, 0.0, 2.0, 0.3) == 2.0


def test_fhan_is_odd_and_continuous():
    xs = np.linspace(-0.5, 0.5, 401)
    vals = np.array([fhan(x, 0.1, 2.0, 0.3) for x in xs])
    assert np.max(np.abs(np.diff(vals))) < 0.05  # no jumps on a fine grid
    for x in xs[::20]:
        assert fhan(-x, -0.1, 2.0, 0.3) == pytest.approx(-fhan(x, 0.1, 2.0, 0.3), abs=1e-12)


def test_fal_hand_values():
    assert fal(0.5, 0.25, 0.14) == pytest.approx(0.5 ** 0.25)
    assert fal(-0.5, 0.25, 0.14) == pytest.approx(-(0.5 ** 0.25))
    assert fal(0.1, 0.25, 0.14) == pytest.approx(0.1 / 0.14 ** 0.75)
    # Continuous at |e| = delta: delta / delta^(1 - a) = delta^a.
    assert fal(0.14, 1.5, 0.14) == pytest.approx(0.14 ** 1.5)
    assert fal(0.14 + 1e-12, 1.5, 0.14) == pytest.approx(0.14 ** 1.5)


def test_feedback_laws():
    assert pd_law(0.1, -0.2, 4.0, 4.0) == pytest.approx(0.4 - 0.8)
    assert fal_law(0.5, 0.05, 4.0, 4.0, 0.25, 1.5, 0.14) == pytest.approx(
        4 * 0.5 ** 0.25 + 4 * 0.05 / 0.14 ** -0.5)


@pytest.mark.parametrize("r0,h0", [(2.0, 0.3), (200.0, 0.5), (200.0, 0.04), (50.0, 0.03)])
def test_td_step_has_no_overshoot(r0, h0):
    td = TrackingDifferentiator(r0, h0, 0.02)
    out = np.array([td.update(1.0)[0] for _ in range(3000)])
    assert out.max() <= 1.0 + 1e-9
    assert out[-1] == pytest.approx(1.0, abs=1e-6)


def test_td_with_h0_equal_h_overshoots_slightly():
    # Updating v1 and v2 both from the old state, h0 = h overshoots a step by
    # about 0.5% (r0 = 200); h0 >= 1.5 h (the paper uses 15-25 h) does not.
    td = TrackingDifferentiator(200.0, 0.02, 0.02)
    peak = max(td.update(1.0)[0] for _ in range(3000))
    assert 1.0 < peak < 1.01


def test_td_ramp_lag_is_2_h0_V():
    # Steady state on a ramp: fhan = 0, so v1 - v = -2 h0 V in the linear zone.
    h, h0, V = 0.02, 0.3, 0.15
    td = TrackingDifferentiator(2.0, h0, h)
    for k in range(5000):
        v = V * k * h
        v1_before = td.v1
        td.update(v)
    assert v - v1_before == pytest.approx(2 * h0 * V, rel=1e-9)
    assert td.v2 == pytest.approx(V, rel=1e-9)


def test_td_derivative_of_a_sine():
    # In the linear zone the TD is 1 / (h0 s + 1)^2: v2 is the derivative of the
    # input passed through that filter (gain 1/(1 + (w h0)^2), lag 2 atan(w h0)).
    h, h0, r0, w = 0.001, 0.05, 400.0, 0.8
    td = TrackingDifferentiator(r0, h0, h)
    ts = np.arange(0, 20, h)
    v2 = np.array([td.update(math.sin(w * t))[1] for t in ts])
    gain = 1 / (1 + (w * h0) ** 2)
    lag = 2 * math.atan(w * h0)
    want = gain * w * np.cos(w * ts - lag)
    late = ts > 5
    assert np.max(np.abs(v2[late] - want[late])) < 2e-3 * w


def test_td_rate_bound():
    td = TrackingDifferentiator(2.0, 0.3, 0.02, v_max=0.1)
    v2 = [td.update(5.0)[1] for _ in range(500)]
    assert max(v2) == pytest.approx(0.1)


def test_td_rejects_bad_params():
    with pytest.raises(ConfigError, match="h"):
        TrackingDifferentiator(2.0, 0.3, 0.0)


def _run_eso(method, h=0.01, wo=20.0, f=0.7, b0=2.0, steps=600):
    """ESO on exact samples of y'' = f + b0 u, u held over each period."""
    eso = LinearESO(wo, b0, h, method)
    y, yd = 0.3, -0.1
    eso.reset(0.0)
    u_prev = 0.0
    for k in range(steps):
        z = eso.update(y, u_prev)
        state = (y, yd, f)
        u = 0.2 * math.sin(0.5 * k * h)
        acc = f + b0 * u
        y, yd = y + h * yd + 0.5 * h * h * acc, yd + h * acc
        u_prev = u
    return np.array(z), np.array(state)


def test_zoh_eso_is_exact_on_the_sampled_double_integrator():
    # The current estimator uses the exact ZOH model, so once the transient of
    # its poles at exp(-wo h) has died out the estimates are exact.
    z, want = _run_eso("zoh")
    assert_allclose(z, want, atol=1e-9)


def test_euler_eso_converges_with_one_sample_of_lag():
    # Explicit Euler lags a ramp by about one sample (h |y'|) and biases the
    # disturbance estimate by O(h); both vanish as h -> 0.
    z, want = _run_eso("euler")
    assert abs(z[0] - want[0]) < 1.5 * 0.01 * abs(want[1])
    assert abs(z[2] - want[2]) < 5e-3
    z_fine, want_fine = _run_eso("euler", h=0.001, steps=6000)
    assert abs(z_fine[2] - want_fine[2]) < abs(z[2] - want[2]) / 5


def _error_matrix(method, wo, h):
    # The ESO update is linear in z when y = u = 0: its columns give A.
    eso = LinearESO(wo, 1.0, h, method)
    cols = []
    for i in range(3):
        e = [0.0, 0.0, 0.0]
        e[i] = 1.0
        eso.reset(*e)
        cols.append(eso.update(0.0, 0.0))
    return np.array(cols).T


def test_zoh_eso_has_triple_pole_at_exp_minus_wo_h():
    wo, h = 8.0, 0.02
    A = _error_matrix("zoh", wo, h)
    beta = math.exp(-wo * h)
    assert_allclose(np.poly(A), np.poly([beta] * 3), atol=1e-12)


def test_euler_eso_poles():
    # Explicit Euler maps the continuous triple pole -wo to 1 - wo h.
    wo, h = 8.0, 0.02
    A = _error_matrix("euler", wo, h)
    assert_allclose(np.poly(A), np.poly([1 - wo * h] * 3), atol=1e-12)


def test_eso_rejects_unknown_method():
    with pytest.raises(ConfigError, match="euler"):
        LinearESO(8.0, 0.24, 0.02, "rk4")
