"""python-control interop: the plant and the closed loop as nlsys, the linear ADRC channel."""

import math

import numpy as np
import pytest

import bsrtrack as bt
from bsrtrack.model import rk4

ct = pytest.importorskip("control")
from scipy.optimize import brentq  # noqa: E402

from bsrtrack.interop import (  # noqa: E402
    channel_margins,
    closed_loop_system,
    closed_loop_x0,
    ladrc_channel,
    plant_system,
    scenario_channels,
)

H = 0.02


def test_plant_matches_rk4_over_150_s():
    sys = plant_system()
    dt = 0.01
    T = np.arange(15001) * dt
    tau = np.array([0.3, 0.02, 0.004])  # a constant wrench: a spiral with sway drift
    x0 = np.array([0.5, -1.0, 0.3, 0.05, 0.0, 0.01])
    resp = ct.input_output_response(sys, T, np.tile(tau[:, None], (1, T.size)), X0=x0,
                                    solve_ivp_kwargs={"method": "DOP853", "rtol": 1e-11,
                                                      "atol": 1e-12})
    x, X = x0.copy(), [x0]
    for _ in range(T.size - 1):
        x = rk4(x, tau, dt)
        X.append(x)
    X = np.array(X).T
    assert resp.state_labels == ["x", "y", "psi", "u", "v", "r"]
    assert np.hypot(*(resp.states[:2] - X[:2])).max() < 1e-6  # [m]
    assert np.hypot(*X[:2, -1] - X[:2, 0]) > 1.0  # it went somewhere


def test_plant_linearisation_and_trim_by_hand():
    p = bt.BSRParams()
    sys = plant_system(p)
    lin = ct.linearize(sys, np.zeros(6), np.zeros(3))
    # At rest eq. (4) decouples: u' = (tau_u - d11 u) / m11, and so on.
    np.testing.assert_allclose(np.diag(lin.A)[3:], [-p.d11 / p.m11, -p.d22 / p.m22,
                                                    -p.d33 / p.m33], rtol=1e-6)
    np.testing.assert_allclose(np.diag(lin.B[3:]), [1 / p.m11, 1 / p.m22, 1 / p.m33], rtol=1e-6)
    # Steady surge at V: the thrust that balances the damping, tau_u = d11 V.
    V = 0.15
    op = ct.find_eqpt(sys, [0, 0, 0, 0.1, 0, 0], [0.0, 0.0, 0.0], y0=[0, 0, 0, V, 0, 0],
                      ix=[0, 1, 2, 4, 5], iu=[1, 2], iy=[3], dx0=[V, 0, 0, 0, 0, 0], idx=[3],
                      return_result=True)
    assert op.result.success
    assert op.states[3] == pytest.approx(V, rel=1e-9)
    assert op.inputs[0] == pytest.approx(p.d11 * V, rel=1e-6)
    # A current enters the kinematics only (relative-velocity form): drift at its speed.
    T = np.linspace(0, 2.0, 21)
    drift = ct.input_output_response(sys, T, 0.0, X0=np.zeros(6), params={"vcx": 0.1, "vcy": -0.05})
    np.testing.assert_allclose(drift.states[:2, -1], [0.2, -0.1], rtol=1e-9)
    assert np.abs(drift.states[3:]).max() == 0.0


@pytest.mark.parametrize("name", ["paper-circle", "paper-straight-los", "adrc-plus-circle"])
def test_closed_loop_matches_simulate(name):
    sc = bt.load_scenario(name, ["disturbance.kind=none", "simulation.duration=20"])
    cl = closed_loop_system(sc)
    n = sc.simulation.n_steps
    resp = ct.input_output_response(cl, np.arange(n) * sc.simulation.period, 0.0,
                                    X0=closed_loop_x0(sc))
    res = bt.simulate(sc)
    np.testing.assert_allclose(resp.states[:6].T, res.trace[:, 1:7], rtol=0, atol=1e-12)
    # The result's python-control style views line up with TimeResponseData's.
    np.testing.assert_allclose(resp.states[:6], res.states, atol=1e-12)
    np.testing.assert_allclose(resp.time, res.time, atol=1e-12)
    assert list(res.state_labels) == resp.output_labels
    assert cl.state_labels[:9] == ["x", "y", "psi", "u", "v", "r", "adrc_x_v1", "adrc_x_v2",
                                   "adrc_x_z1"]


def test_closed_loop_with_disturbance_camera_and_propellers_matches_simulate():
    sc = bt.load_scenario("paper-circle", [
        "simulation.duration=10", "camera.noise=[0.003, 0.003, 0.005]", "camera.latency=1",
        "camera.rate=25", "propellers.time_constant=0.1", "disturbance.current.gm_sigma=0.01",
        "disturbance.current.velocity=[0.01, 0.0]"])
    cl = closed_loop_system(sc)
    n = sc.simulation.n_steps
    resp = ct.input_output_response(cl, np.arange(n) * sc.simulation.period, 0.0,
                                    X0=closed_loop_x0(sc))
    np.testing.assert_allclose(resp.states[:6].T, bt.simulate(sc).trace[:, 1:7], atol=1e-12)
    # A step force on the input moves the robot off that trajectory.
    U = np.zeros((3, n))
    U[0, n // 2:] = 0.5
    pushed = ct.input_output_response(cl, np.arange(n) * sc.simulation.period, U,
                                      X0=closed_loop_x0(sc))
    assert np.abs(pushed.states[0] - resp.states[0]).max() > 1e-3


def test_closed_loop_refuses_python_controllers():
    import dataclasses

    from bsrtrack.nmpc import NMPCConfig
    sc = dataclasses.replace(bt.load_scenario("paper-circle"), controller=NMPCConfig())
    with pytest.raises(bt.ConfigError, match="compiled controller"):
        closed_loop_system(sc)


# --- the linear ADRC of one channel against a derivation by hand ---------------------------

def _hand_loop(kp, kd, wo, b0, b, h):
    """L(z) of the Euler-ESO ADRC around b / s^2, TD bypassed, derived in the z-domain.

    The ESO step at period k (measurement y_k, last input u_{k-1}):
    z_k = M z_{k-1} + g u_{k-1} + l y_k, M = I + h A - l c, g = h b0 e2,
    l = h (3 wo, 3 wo^2, wo^3); the law u_k = -f z_k, f = (kp, kd, 1) / b0.
    Then Z = (zI - M)^-1 (g U + z l Y) and U = -f Z give
    C_y(z) = U/Y = -z f (zI - M)^-1 l / (1 + f (zI - M)^-1 g); the ZOH
    double integrator is P(z) = b h^2 (z + 1) / (2 (z - 1)^2), and L = -C_y P.
    """
    A = np.array([[0, 1, 0], [0, 0, 1], [0, 0, 0]], float)
    c = np.array([1.0, 0, 0])
    l = h * np.array([3 * wo, 3 * wo**2, wo**3])
    M = np.eye(3) + h * A - np.outer(l, c)
    g = np.array([0, h * b0, 0])
    f = np.array([kp, kd, 1.0]) / b0

    def L(w):
        zz = np.exp(1j * np.atleast_1d(w) * h)[:, None, None]
        R = np.linalg.inv(zz * np.eye(3) - M)
        cy = -zz[:, 0, 0] * (R @ l @ f) / (1 + R @ g @ f)
        P = b * h * h * (zz[:, 0, 0] + 1) / (2 * (zz[:, 0, 0] - 1) ** 2)
        return -cy * P
    return L


def _hand_margins(L, h):
    w = np.geomspace(1e-3, math.pi / h * (1 - 1e-9), 6000)

    def roots(f):
        v = f(w)
        return [brentq(lambda x: f(x)[0], w[i], w[i + 1], xtol=1e-14)
                for i in np.nonzero(np.sign(v[:-1]) != np.sign(v[1:]))[0]]
    wgc = roots(lambda x: np.abs(L(x)) - 1)
    wpc = [x for x in roots(lambda x: L(x).imag) if L(x)[0].real < 0]
    gms = [1 / abs(L(x)[0]) for x in wpc]
    pms = [180 + math.degrees(np.angle(L(x)[0])) for x in wgc]
    return {"gm_upper": min(g for g in gms if g > 1), "gm_lower": max(g for g in gms if g < 1),
            "pm": min(pms), "wgc": wgc[int(np.argmin(pms))]}


@pytest.mark.parametrize("ratio", [1.0, 0.5, 2.0])
def test_margins_match_hand_derivation_double_integrator(ratio):
    gains = bt.ChannelGains(kp=4.0, kd=4.0, wo=8.0, b0=0.24)  # Table II X channel
    b = 0.24 * ratio
    ch = ladrc_channel(gains, H, b, eso="euler")
    m = channel_margins(ch)
    ref = _hand_margins(_hand_loop(4.0, 4.0, 8.0, 0.24, b, H), H)
    for key in ("gm_upper", "gm_lower", "pm", "wgc"):
        assert m[key] == pytest.approx(ref[key], rel=1e-7), key
    assert m["delay_margin"] == pytest.approx(math.radians(ref["pm"]) / ref["wgc"], rel=1e-7)
    # The gain margins are where the closed loop's eigenvalues cross the unit circle.
    for gm in (m["gm_upper"], m["gm_lower"]):
        inside = ladrc_channel(gains, H, b * gm ** 0.98, eso="euler")
        outside = ladrc_channel(gains, H, b * gm ** 1.02, eso="euler")
        assert channel_margins(inside)["stable"] and not channel_margins(outside)["stable"]


def test_zoh_eso_separation_principle():
    """With b = b0 and the ZOH ESO the closed-loop poles are the sampled PD's and the
    observer's triple pole exp(-wo h) (plus one at 0, the held input)."""
    kp, kd, wo = 4.0, 4.0, 8.0
    ch = ladrc_channel(bt.ChannelGains(kp=kp, kd=kd, wo=wo, b0=0.25), H, 0.25, eso="zoh")
    ev = np.linalg.eigvals(ch.closed_loop.A)
    # PD on the ZOH double integrator: det(zI - Phi + Gamma k) by hand.
    pd = np.roots([1, -(2 - kd * H - kp * H * H / 2), 1 - kd * H + kp * H * H / 2])
    expected = np.concatenate([pd, [math.exp(-wo * H)] * 3, [0.0]])
    for e in expected:  # a triple root moves by ~eps^(1/3) under rounding
        assert np.min(np.abs(ev - e)) < 1e-4
    assert np.sort(np.abs(ev))[-1] == pytest.approx(max(abs(pd)), rel=1e-9)


def test_td_is_outside_the_loop():
    g = bt.ChannelGains()
    a, b = ladrc_channel(g, H, 0.25, td=False), ladrc_channel(g, H, 0.25, td=True)
    w = np.array([0.3, 3.0, 30.0])
    from bsrtrack.interop.ladrc import loop_response
    np.testing.assert_allclose(loop_response(a, w), loop_response(b, w), rtol=1e-6)
    # Continuous-time limits by hand (kp = wc^2, kd = 2 wc, wc = 2): bypassed, y/r =
    # kp / (s + wc)^2, -3 dB at wc sqrt(sqrt(2) - 1); with the TD in its linear zone
    # (v1 = r / (h0 s + 1)^2, v2 = s v1), y/r = (kp + kd s) / (s + wc)^2 / (h0 s + 1)^2.
    assert channel_margins(a)["bandwidth"] == pytest.approx(2 * math.sqrt(math.sqrt(2) - 1),
                                                           rel=0.01)
    T = lambda w: abs((4 + 4j * w) / (2 + 1j * w) ** 2 / (0.3j * w + 1) ** 2)  # noqa: E731
    assert channel_margins(b)["bandwidth"] == pytest.approx(
        brentq(lambda w: T(w) - 2 ** -0.5, 0.1, 20), rel=0.03)


def test_as_printed_yaw_unstable_shipped_tunings_stable():
    yaw = scenario_channels("paper-circle-as-printed")["yaw"]
    m = channel_margins(yaw)
    assert not m["stable"] and m["spectral_radius"] == pytest.approx(1.0082, abs=2e-4)
    assert m["b0_over_b"] == pytest.approx(16.55 * 4, rel=1e-6)  # b0 m33
    # The same gains with b = b0 are stable, but only down to a gain ratio far above 1/66.
    nominal = channel_margins(ladrc_channel(bt.load_scenario("paper-circle-as-printed")
                                            .controller.yaw, H, damping=0.06))
    assert nominal["stable"] and nominal["gm_lower"] > 1 / 66.2
    for name in ("paper-circle-los", "paper-straight-los", "adrc-plus-circle"):
        m = channel_margins(scenario_channels(name)["yaw"])
        assert m["stable"] and m["pm"] > 30 and m["gm_upper_db"] > 6, name


def test_ladrc_channel_rejects_bad_values():
    with pytest.raises(bt.ConfigError, match="period"):
        ladrc_channel(bt.ChannelGains(), -0.02)
    with pytest.raises(bt.ConfigError, match="delay"):
        ladrc_channel(bt.ChannelGains(), H, delay=-1)
    with pytest.raises(bt.ConfigError, match="ADRC"):
        scenario_channels(bt.load_scenario("paper-circle").__class__(controller=bt.PIDConfig()))


def test_analyze_command_writes_report_and_figures(tmp_path):
    from bsrtrack.cli import main
    out = tmp_path / "an"
    assert main(["analyze", "paper-straight-as-printed", "--out", str(out)]) == 0
    import json
    data = json.loads((out / "analysis.json").read_text())
    assert data["channels"]["yaw"]["stable"] is False
    from strict_json_check import assert_strict_json
    assert assert_strict_json(out) == 2
    back = bt.load_results(out)  # an unstable loop's lower gain margin is -inf dB
    assert back.kind == "analyze" and back.status == "unstable"
    assert back.summary["presets"]["paper-straight-as-printed"]["yaw"]["gm_lower_db"] == \
        -float("inf")
    assert "/presets/paper-straight-as-printed/yaw/gm_lower_db=-Infinity" in data["nonfinite"]
    assert "lies below the lower gain margin" in data["explanations"]["yaw"]
    from bsrtrack.controller import ADRCConfig
    adrc_presets = {p for p in bt.list_scenarios()
                    if isinstance(bt.load_scenario(p).controller, ADRCConfig)}
    assert set(data["presets"]) == adrc_presets and "tuned-pid" not in adrc_presets
    assert data["presets"]["paper-straight-los"]["yaw"]["stable"] is True
    assert (out / "paper-straight-as-printed-bode.png").stat().st_size > 10_000
    assert (out / "paper-straight-as-printed-nyquist.png").stat().st_size > 10_000
    assert "| paper-circle-los | yaw |" in (out / "analysis.md").read_text()
    # Existing results are not overwritten; mistakes exit 2.
    assert main(["analyze", "paper-straight-as-printed", "--out", str(out)]) == 2
    assert main(["analyze", "paper-circle", "--out", str(tmp_path / "b"), "--delay", "-1"]) == 2


def test_result_views_and_xarray():
    res = bt.simulate("paper-straight-los", record_every=5)
    n = len(res.trace)
    assert res.states.shape == (6, n) and res.inputs.shape == (5, n) and res.outputs.shape == (3, n)
    np.testing.assert_array_equal(res.states[2], res.psi)
    np.testing.assert_array_equal(res.inputs[0], res["tau_u"])
    np.testing.assert_array_equal(res.outputs[1], res["y_meas"])
    np.testing.assert_array_equal(res.time, np.arange(n) * 5 * 0.02)
    xr = pytest.importorskip("xarray")
    ds = res.to_xarray()
    assert isinstance(ds, xr.Dataset)
    np.testing.assert_array_equal(ds["e_d"].values, res["e_d"])
    np.testing.assert_array_equal(ds["time"].values, res.time)
    assert ds.attrs["metric_ed_ss"] == res.metrics["ed_ss"] and ds.attrs["success"] == 1


def test_closed_loop_linearises_stable_at_the_end_of_a_converged_run():
    sc = bt.load_scenario("paper-straight-los", ["disturbance.kind=none",
                                                  "simulation.duration=100"])
    cl = closed_loop_system(sc)
    n = sc.simulation.n_steps
    resp = ct.input_output_response(cl, np.arange(n) * 0.02, 0.0, X0=closed_loop_x0(sc))
    lin = ct.linearize(cl, resp.states[:, -1], np.zeros(3), t=(n - 1) * 0.02, copy_names=True)
    assert lin.dt == 0.02 and lin.state_labels[:3] == ["x", "y", "psi"]
    # The ADRC+ target-rate, yaw-acceleration, current observer, sideslip filter,
    # path parameter, approach and travel-direction states (adrc_dev_*, adrc_rr_*,
    # adrc_cur_*, adrc_slip_corr, adrc_prog_*, adrc_approach, adrc_tail) are off in
    # this preset: nothing writes them, so each is a mode at 1 of its own; leave them out.
    keep = [i for i, name in enumerate(lin.state_labels)
            if not name.startswith(("adrc_dev_", "adrc_rr_", "adrc_cur_", "adrc_slip_",
                                    "adrc_prog_", "adrc_approach", "adrc_tail"))]
    assert len(keep) == len(lin.state_labels) - 22
    mags = np.sort(np.abs(np.linalg.eigvals(lin.A[np.ix_(keep, keep)])))
    # Two modes at exactly 1: each angle unwrapper (heading, yaw reference) carries its
    # branch offset (unwrapped - last), which nothing feeds back on.  The rest decay.
    np.testing.assert_allclose(mags[-2:], 1.0, atol=1e-9)
    assert mags[-3] < 0.999
