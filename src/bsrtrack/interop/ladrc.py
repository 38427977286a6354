"""One ADRC channel as a discrete linear system, and its stability margins.

In its linear zone (PD law, linear ESO, TD in its linear zone, no
saturation) one channel of the framework (eq. 9-13) is a linear
time-invariant controller from the reference ``r`` and the measurement
``y`` to the force ``u``.  `ladrc_channel` reads its matrices off the
compiled controller itself (``bsrtrack.kernels.tracking.adrc_step``, which
is linear there: its response to each unit state and input), closes it
around the channel's plant ``b / (s (s + a))`` sampled with a zero-order
hold, optionally behind a measurement delay, and `channel_margins` gives
the loop's gain, phase and delay margins and closed-loop bandwidth.
"""

import math
from dataclasses import dataclass

import numpy as np

from ..controller import ADRCConfig
from ..errors import ConfigError
from ..kernels import controllers as KC
from ..kernels import tracking as Kt
from ..kernels.camera import CAM_RATIO
from ..kernels.outputs import N_CTRL_OUT, O_TAU_U_DEM
from ..kernels.reference import N_REF, XR
from ..thrusters import ThrusterParams

__all__ = ["LADRCChannel", "ladrc_channel", "channel_margins", "loop_response",
           "scenario_channels"]

_EPS = 1e-6  # unit perturbation: inside the TD's linear zone, exact for the linear ESO


@dataclass(frozen=True)
class LADRCChannel:
    """The discrete linear ADRC of one channel around its plant.

    Attributes
    ----------
    controller : control.StateSpace
        Inputs ``r, y``, output ``u`` [N or N m], ``dt = period``; states
        the TD (when included), the ESO ``z1 z2 z3`` and the last input.
    plant : control.StateSpace
        ``b_true / (s (s + damping))`` sampled with a zero-order hold,
        measured ``delay`` periods late; input ``u``, output ``y``.
    loop : control.StateSpace
        The loop broken at the plant input, ``L(z) = -C_y(z) P(z)``: the
        closed loop is stable when ``1 + L`` has no zeros outside the unit circle.
    closed_loop : control.StateSpace
        Reference ``r`` to output ``y``.
    period, b0, b_true, damping : float
    delay : int
        Measurement delay [control periods].
    gains, eso, td
        The arguments it was built from.
    """

    controller: object
    plant: object
    loop: object
    closed_loop: object
    period: float
    b0: float
    b_true: float
    damping: float
    delay: int
    gains: object = None
    eso: str = "zoh"
    td: bool = False


def _controller_matrices(gains, period, eso, td):
    """``(A, B, C, D)`` of one channel, from the compiled step's unit responses."""
    cfg = ADRCConfig(x=gains, eso=eso, eso_input="commanded", feedforward=not td)
    cp = cfg.as_array(period)
    q = ThrusterParams().as_array()
    s = Kt.SX
    idx = ([s + Kt.V1, s + Kt.V2] if td else []) + [s + Kt.Z1, s + Kt.Z2, s + Kt.Z3, Kt.S_UX]
    n = len(idx)
    ref = np.zeros((1, N_REF))
    out = np.zeros(N_CTRL_OUT)

    def step(state, r, y):
        st = np.zeros(KC.N_CTRL_STATE)
        st[idx] = state
        ref[0, XR] = r
        # Heading 0: the X channel alone makes the surge force (eq. 16).
        Kt.adrc_step(st, cp, q, y, 0.0, 0.0, ref, 0, out)
        return st[idx].copy(), out[O_TAU_U_DEM]

    x0, u0 = step(np.zeros(n), 0.0, 0.0)
    A, C = np.empty((n, n)), np.empty((1, n))
    B, D = np.empty((n, 2)), np.empty((1, 2))
    for j in range(n):
        e = np.zeros(n)
        e[j] = _EPS
        xn, un = step(e, 0.0, 0.0)
        A[:, j], C[0, j] = (xn - x0) / _EPS, (un - u0) / _EPS
    for j, (r, y) in enumerate(((_EPS, 0.0), (0.0, _EPS))):
        xn, un = step(np.zeros(n), r, y)
        B[:, j], D[0, j] = (xn - x0) / _EPS, (un - u0) / _EPS
    names = (["td_v1", "td_v2"] if td else []) + ["eso_z1", "eso_z2", "eso_z3", "u_prev"]
    return A, B, C, D, names, cp[Kt.CH_X + Kt.AC_B0]


def _close(plant, A, B, C, D, h):
    """Reference to output with ``u = C x_c + D [r, y]`` fed back: one copy of each state."""
    import control as ct
    Ap, Bp, Cp = plant.A, plant.B, plant.C
    np_, nc = Ap.shape[0], A.shape[0]
    Acl = np.zeros((np_ + nc, np_ + nc))
    Acl[:np_, :np_] = Ap + Bp @ D[:, 1:] @ Cp
    Acl[:np_, np_:] = Bp @ C
    Acl[np_:, :np_] = B[:, 1:] @ Cp
    Acl[np_:, np_:] = A
    Bcl = np.vstack([Bp @ D[:, :1], B[:, :1]])
    Ccl = np.hstack([Cp, np.zeros((1, nc))])
    return ct.ss(Acl, Bcl, Ccl, [[0.0]], dt=h, inputs=["r"], outputs=["y"], name="closed_loop")


def ladrc_channel(gains, period, b_true=None, *, damping=0.0, eso="zoh", td=False, delay=0):
    """The discrete linear ADRC of one channel, alone and around its plant.

    Parameters
    ----------
    gains : ChannelGains
        TD, ESO and feedback parameters (Table II row); angle units as given
        in ``gains.units``.  A ``"fal"`` law is taken in its linear zone.
    period : float
        Control period h [s].
    b_true : float, optional
        The plant's true input gain [unit/s^2 per N or N m] (default: the
        controller's b0, i.e. a perfect estimate).
    damping : float
        The plant's velocity damping ``a`` of ``y'' = b u - a y'`` [1/s]
        (``d/m`` of eq. 4; 0 for a pure double integrator).
    eso : {"zoh", "euler"}
        ESO discretisation.
    td : bool
        Include the tracking differentiator (linear zone) between ``r`` and
        the feedback law; False bypasses it (``r`` enters the PD directly,
        with zero rate).  The TD lies outside the loop: it changes the
        closed loop from ``r``, not the loop's margins.
    delay : int
        Measurement delay [control periods] (camera latency, computation).

    Returns
    -------
    LADRCChannel
    """
    import control as ct
    if not (period > 0 and math.isfinite(period)):
        raise ConfigError(f"period must be > 0 s, got {period!r}")
    if not (isinstance(delay, (int, np.integer)) and delay >= 0):
        raise ConfigError(f"delay must be a whole number of periods >= 0, got {delay!r}")
    A, B, C, D, names, b0 = _controller_matrices(gains, float(period), eso, td)
    b = b0 if b_true is None else float(b_true)
    if not (math.isfinite(b) and b != 0):
        raise ConfigError(f"b_true must be a finite nonzero gain, got {b_true!r}")
    h = float(period)
    ctrl = ct.ss(A, B, C, D, dt=h, inputs=["r", "y"], outputs=["u"], states=names,
                 name="ladrc")
    cont = ct.ss([[0.0, 1.0], [0.0, -float(damping)]], [[0.0], [b]], [[1.0, 0.0]], [[0.0]])
    plant = ct.c2d(cont, h, "zoh")
    if delay:
        shift = ct.tf([1.0], [1.0] + [0.0] * int(delay), dt=h)
        plant = ct.ss(shift) * plant
    plant = ct.ss(plant.A, plant.B, plant.C, plant.D, dt=h, inputs=["u"], outputs=["y"],
                  name="plant")
    c_y = ct.ss(A, B[:, 1:], C, D[:, 1:], dt=h)
    loop = -(c_y * plant)
    closed = _close(plant, A, B, C, D, h)
    return LADRCChannel(ctrl, plant, loop, closed, h, float(b0), b, float(damping), int(delay),
                        gains, eso, bool(td))


def _roots(f, w):
    """Zeros of ``f`` on the grid ``w``, refined by Brent's method."""
    from scipy.optimize import brentq
    v = f(w)
    out = []
    for i in np.nonzero(np.sign(v[:-1]) * np.sign(v[1:]) < 0)[0]:
        out.append(brentq(lambda x: float(f(np.array([x]))[0]), w[i], w[i + 1], xtol=1e-13,
                          rtol=1e-13))
    return np.array(out)


def _response(sys, z):
    """``C (zI - A)^-1 B + D`` of a SISO state space at the points ``z``, batched."""
    A, B, C, D = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
    z = np.atleast_1d(z)
    M = z[:, None, None] * np.eye(A.shape[0]) - A
    x = np.linalg.solve(M, np.broadcast_to(B[:, :1], (z.size,) + B[:, :1].shape))
    return (C[:1] @ x)[:, 0, 0] + D[0, 0]


def loop_response(ch, w):
    """``L(exp(j w h))`` of a channel's loop at frequencies ``w`` [rad/s]."""
    return _response(ch.loop, np.exp(1j * np.asarray(w, dtype=float) * ch.period))


def channel_margins(ch, n_grid=4000):
    """Stability margins and bandwidth of `ladrc_channel`'s loop.

    Crossovers are found on a logarithmic grid up to the Nyquist frequency
    ``pi / h`` and refined to 1e-13.

    Returns
    -------
    dict
        ``stable`` (closed-loop spectral radius < 1) and ``spectral_radius``;
        ``gm_upper``: the factor by which the plant gain may grow before the
        loop turns unstable (inf if never), ``gm_lower``: the factor it may
        shrink to (0 if any), both also in dB; ``pm`` [deg] and ``wgc``
        [rad/s] at the gain crossover of smallest phase margin; ``delay_margin``
        [s] (and ``delay_margin_periods``): the extra delay that closes the
        smallest ratio of phase margin to crossover frequency; ``bandwidth``
        [rad/s]: where ``|y/r|`` first falls 3 dB below its zero-frequency
        value; ``b0_over_b``.  Margins of an unstable loop say how far it
        is from the stable set, not how robust it is.
    """
    h = ch.period
    nyq = math.pi / h
    rho = float(np.max(np.abs(np.linalg.eigvals(ch.closed_loop.A))))
    w = np.geomspace(1e-4, nyq * (1 - 1e-9), n_grid)
    wgc = _roots(lambda x: np.abs(loop_response(ch, x)) - 1.0, w)
    wpc = _roots(lambda x: loop_response(ch, x).imag, w)
    lpc = loop_response(ch, wpc) if wpc.size else np.zeros(0, complex)
    gm = 1.0 / np.abs(lpc[lpc.real < 0])
    upper, lower = gm[gm > 1.0], gm[gm < 1.0]
    out = {"stable": rho < 1.0, "spectral_radius": rho,
           "gm_upper": float(upper.min()) if upper.size else math.inf,
           "gm_lower": float(lower.max()) if lower.size else 0.0}
    out["gm_upper_db"] = 20 * math.log10(out["gm_upper"]) if upper.size else math.inf
    out["gm_lower_db"] = 20 * math.log10(out["gm_lower"]) if lower.size else -math.inf
    if wgc.size:
        # Phase margin: the angle from -180 deg to L, in (-180, 180].
        pm = np.rad2deg(np.angle(-loop_response(ch, wgc)))
        i = int(np.argmin(pm))
        out["pm"], out["wgc"] = float(pm[i]), float(wgc[i])
        dm = np.where(pm > 0, np.deg2rad(pm) / wgc, 0.0)
        out["delay_margin"] = float(dm.min())
    else:
        out["pm"], out["wgc"], out["delay_margin"] = math.inf, math.nan, math.inf
    out["delay_margin_periods"] = out["delay_margin"] / h
    dc = abs(_response(ch.closed_loop, np.array([1.0 + 0j]))[0])
    wbw = _roots(lambda x: np.abs(_response(ch.closed_loop, np.exp(1j * x * h)))
                 - dc / math.sqrt(2.0), w)
    out["bandwidth"] = float(wbw[0]) if (wbw.size and out["stable"]) else math.nan
    out["b0_over_b"] = ch.b0 / ch.b_true
    return out


def scenario_channels(scenario, *, delay=None):
    """`ladrc_channel` for the X, Y and yaw channels of a scenario's ADRC.

    Each channel's plant comes from linearising `bsrtrack.interop.plant_system`
    at rest: X and Y are the surge dynamics (the robot heading along the
    axis; ``b = 1/m11``, ``a = d11/m11``), yaw is ``b = 1/m33``, ``a =
    d33/m33``.  ``delay`` [periods] defaults to the camera's latency.

    Returns
    -------
    dict
        ``{"x": LADRCChannel, "y": ..., "yaw": ...}``
    """
    import control as ct

    from ..scenario import Scenario, load_scenario
    from .systems import plant_system
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    cfg = scenario.controller
    if not isinstance(cfg, ADRCConfig):
        raise ConfigError(f"analyze covers the ADRC controllers (adrc, adrc-plus); "
                          f"{scenario.name} has {type(cfg).__name__}")
    if delay is None:
        cam = scenario.camera.as_array(scenario.simulation.control_rate)
        delay = int(cam[CAM_RATIO]) * scenario.camera.latency
    lin = ct.linearize(plant_system(scenario.plant), np.zeros(6), np.zeros(3))
    # Rows u' and r' of the linearised eq. (4): input gain and damping per channel.
    surge = (lin.B[3, 0], -lin.A[3, 3])
    yaw = (lin.B[5, 2], -lin.A[5, 5])
    h = scenario.simulation.period
    return {
        "x": ladrc_channel(cfg.x, h, surge[0], damping=surge[1], eso=cfg.eso,
                           td=not cfg.feedforward, delay=delay),
        "y": ladrc_channel(cfg.y, h, surge[0], damping=surge[1], eso=cfg.eso,
                           td=not cfg.feedforward, delay=delay),
        "yaw": ladrc_channel(cfg.yaw, h, yaw[0], damping=yaw[1], eso=cfg.eso,
                             td=not cfg.yaw_feedforward, delay=delay),
    }
