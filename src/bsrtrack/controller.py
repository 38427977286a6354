"""The paper's tracking framework (Section III) and the controller interface.

Compiled controllers (the ADRC framework here, the baselines in
``bsrtrack.baselines``) are objects over one kernel,
``bsrtrack.kernels.controllers.controller_step``: the same code the
simulator and the batch engine run, so ``step`` can be called at 50 Hz on a
real robot.
"""

from dataclasses import dataclass, field

import numpy as np

from ._validate import choice, fail, finite, nonnegative, positive
from .adrc import ESO_METHODS
from .contract import CompiledController, reference_row  # noqa: F401  (public here too)
from .errors import ConfigError
from .kernels import controllers as KC
from .kernels import tracking as K
from .kernels.adrc import LAW_FAL, LAW_PD
from .kernels.guidance import YAW_AZIMUTH, YAW_LOS
from .units import to_radians

__all__ = ["ChannelGains", "ADRCConfig", "ADRCPlusConfig", "CompiledController",
           "ADRCController", "reference_row"]  # the last two re-exported from .contract

_LAWS = {"pd": LAW_PD, "fal": LAW_FAL}
_INPUTS = {"applied": K.INPUT_APPLIED, "commanded": K.INPUT_COMMANDED}
YAW_MODES = {"azimuth": YAW_AZIMUTH, "los": YAW_LOS}
_TD_INITS = {"measured": K.TD_INIT_MEASURED, "reference": K.TD_INIT_REFERENCE}


@dataclass(frozen=True)
class ChannelGains:
    """TD, ESO and feedback parameters of one ADRC channel (Table II).

    Attributes
    ----------
    r0 : float
        TD speed factor [unit/s^2].
    h0 : float
        TD filter factor [s].
    h : float or None
        TD integration step [s]; None (the default): the control period.
    v_max : float
        Bound on the TD's derivative output [unit/s]; 0 for none.
    kp, kd : float
        Feedback gains [1/s^2, 1/s].
    wo : float
        ESO bandwidth [rad/s].
    b0 : float
        Input gain estimate [unit/s^2 per N or N m].
    feedback : {"pd", "fal"}
        Linear PD of eq. (13), or Han's fal-based law with ``a1, a2, delta``.
    a1, a2, delta : float
        fal exponents and linear-zone width [unit].
    units : {"rad", "deg"}
        Angle unit of ``r0``, ``b0``, ``v_max`` and ``delta`` (yaw channel):
        "deg" reads them per degree and converts them to radians.
    """

    r0: float = 2.0
    h0: float = 0.3
    h: float | None = None
    v_max: float = 0.0
    kp: float = 4.0
    kd: float = 4.0
    wo: float = 8.0
    b0: float = 0.24
    feedback: str = "pd"
    a1: float = 0.25
    a2: float = 1.5
    delta: float = 0.14
    units: str = "rad"

    def __post_init__(self):
        positive(self, "r0", "h0", "wo", "delta", "a1", "a2")
        if self.h is not None:
            positive(self, "h")
        nonnegative(self, "v_max", "kp", "kd")
        choice(self, "feedback", tuple(_LAWS))
        choice(self, "units", ("rad", "deg"))
        finite(self, "b0")
        if self.b0 == 0:
            fail(self, "b0", "must be a finite nonzero number", self.b0)

    def as_fields(self, period=None):
        """Kernel block by field name (``bsrtrack.kernels.tracking.ADRC_CHANNEL``).

        ``period`` [s] is the TD step when ``h`` is None.  The ESO gains
        ``l1 .. l3`` are 0 here; `ADRCConfig.as_array` computes them.
        """
        u = self.units
        h = period if self.h is None else self.h
        if h is None:
            raise ConfigError("ChannelGains.h is None (the control period): pass the period")
        return {
            "r0": to_radians(self.r0, u), "h0": self.h0, "td_h": h,
            "v_max": to_radians(self.v_max, u), "kp": self.kp, "kd": self.kd, "wo": self.wo,
            "b0": to_radians(self.b0, u), "law": _LAWS[self.feedback], "a1": self.a1,
            "a2": self.a2, "delta": to_radians(self.delta, u), "l1": 0.0, "l2": 0.0, "l3": 0.0,
        }


def _yaw_defaults():
    return ChannelGains(r0=200.0, h0=0.5, kp=25.0, kd=10.0, wo=20.0, b0=16.55)


@dataclass(frozen=True)
class ADRCConfig:
    """The three-ADRC framework and its implementation choices.

    Attributes
    ----------
    x, y, yaw : ChannelGains
        Table II, row by row.
    eso : {"zoh", "euler"}
        ESO discretisation (the paper does not say).
    eso_input : {"applied", "commanded"}
        Feed the ESOs the wrench delivered after allocation, or each
        channel's own command (eq. 11).
    yaw_reference : {"azimuth", "los"}
        The paper's azimuth beta, or the line-of-sight blend
        ``atan2(yr' + kb e_y, xr' + kb e_x)``.
    los_gain : float
        ``kb`` of the line-of-sight blend [1/s].
    td_init : {"measured", "reference"}
        Where the TDs start: at the measured pose, or at the reference.
    feedforward : bool
        X/Y track the reference itself with its velocity and acceleration
        (``u0 = kp e + kd e' + a_ref``) instead of the TD's lagging output.
    sideslip : bool
        Steer the course rather than the heading: subtract the sideslip
        estimated from the ESO velocities from the yaw reference.
    yaw_feedforward : bool
        Yaw tracks its reference directly (no TD lag) with the path heading's
        rate as the rate reference.
    yaw_priority : bool
        The yaw moment takes the allocator's margin first and surge gets what
        is left, instead of eq. (8)'s proportional scaling of both.
    surge_gate : float
        Exponent ``n`` of the surge gate: forward surge times
        ``max(cos(e_psi), 0)^n`` with ``e_psi`` the heading error (0: off).
    speed_margin : float
        No forward surge while the ESO speed estimate along the heading
        exceeds the reference speed by more than this [m/s] (0: off).
    yaw_preview : float
        Preview [s] (0: off): the yaw channel (LOS course, heading rate and
        acceleration feed-forward) steers by the reference row this far ahead
        while X and Y track the row of now, so the heading starts turning
        before a corner it cannot turn in time.  Reads the whole reference
        table (`bsrtrack.simulate`, `simulate_batch`); a controller stepped a
        row at a time steers by its row; near the end of the table, by its
        last row.  On a smooth curve it steers toward a chord of the path
        (inward).
    approach_distance : float
        Approach phase [m] (0: off): farther than this from the reference
        point, the braking curve's share is ``approach_brake`` instead of
        ``yaw_brake`` and the speed margin ``approach_margin`` instead of
        ``speed_margin``; within half of it the tracking values; linear in
        between (`bsrtrack.kernels.tracking._approach`).
    approach_brake : float
        ``yaw_brake`` (0 to 1) of the approach phase.
    approach_margin : float
        ``speed_margin`` [m/s] of the approach phase.
    approach_once : bool
        With ``approach_distance``: the approach phase starts with the run
        and ends for good (a bumpless handover along the same linear blend)
        once the robot is within half the distance; later excursions are
        met with the tracking values.  False: the phase returns whenever
        the robot is that far from the reference point.
    approach_heading : float
        With ``approach_distance``: a heading error [rad] to the yaw target
        from which the robot approaches as well (weight 0 up to half of it,
        1 from it, linear between; the larger of this and the distance's
        weight counts), so a start on the path but pointing away gets the
        approach's braking share too (0: distance only).
    hold_estimate : bool
        While the reference is at rest (slower than 0.01 m/s): the hold test
        of ``hold_radius`` and the course to the point use the X/Y ESOs'
        position estimates instead of the measured position.  At a point the
        course is the direction to it, which a camera's millimetres of noise
        swing round; the estimates are the measurement filtered by the
        observers (bandwidth ``x.wo``, ``y.wo``).
    reverse : bool
        Tail-first travel: when the course at the start (the path heading if
        the reference starts at rest) lies more than 90 degrees from the
        heading, the robot travels tail-first for the whole
        run (heading target = course + pi, "forward" surge = negative surge
        for the surge gate, the speed cap and the speed gate, the sideslip
        measured from the reversed heading), so no initial turn exceeds
        90 degrees.  The model of eq. (1)-(4) and the allocator of eq. (5)-(8)
        are symmetric under that flip; ``e_theta`` is then about pi.
    speed_gate : float
        With ``speed_margin``: exponent ``m`` of a gate on that speed cap,
        ``(v_ref + speed_margin) max(cos(e_psi), 0)^m`` with ``e_psi`` the
        heading error (0: off).  While the heading cannot follow its target
        the robot slows, so the yaw rate it can reach turns it on a small
        radius instead of a wide orbit.
    target_rate : float
        With ``yaw_feedforward``: add the rate at which the yaw target turns
        relative to the path heading (LOS correction, sideslip) to the rate
        reference, as a finite difference filtered with this time constant
        [s] (0: path heading rate only).
    yaw_brake : float
        With ``yaw_feedforward``: share ``beta`` (0 to 1) of the yaw
        acceleration authority ``A = b0 * 4 c a`` [rad/s^2] (eq. 8 with no
        surge; ``c = min(f_max - f_static, f_static - f_min)``) on whose
        braking curve the heading closes a large error ``e``: it turns toward
        its target at most ``sqrt(2 beta A |e|)`` [rad/s] faster than the
        target turns away, and follows the linear PD near the target (and
        while the reference moves slower than 0.01 m/s).  0: the linear PD
        everywhere.  Needs the PD law (``yaw.feedback = "pd"``).
    yaw_accel_feedforward : bool
        With ``yaw_feedforward``: add the path heading's acceleration (the
        difference of its rate over one period [rad/s^2], clipped to
        ``b0 * 4 c a``) to the yaw law's virtual control.
    current_gain : float
        With the LOS yaw reference: gain [1/s] of the current observer
        (0: off).  It estimates the current ``v_c`` [m/s] from the X/Y ESOs'
        ground velocity, as the part of the sway through the water that the
        quasi-steady sway ``-sway_time u r`` does not explain, and steers the
        LOS course through the water, ``atan2(v_r + kb e - v_c)``, with its
        analytic rate as the yaw rate reference and the sideslip taken
        through the water (``bsrtrack.kernels.guidance.current_observe``).
    current_max : float
        Bound on the magnitude of the current estimate [m/s].
    sway_time : float
        ``m11 / d22`` [s] of the quasi-steady sway ``v = -(m11/d22) u r``
        (eq. 4, sway row) the current observer expects (Table I: 0.5 s).
    current_filter : float
        Time constant [s] of the first-order low-pass on the observer's
        innovation (the unexplained sway), which keeps the noise of the
        velocity estimate out of the estimate's rate.
    slip_rate_feedforward : bool
        With ``sideslip`` and ``yaw_feedforward``: add the rate of the
        quasi-steady sideslip to the yaw rate reference.  In a turn the
        robot slips by ``beta = -sway_time r`` (eq. 4, sway row, ``v' = 0``),
        so the compensated heading target ``course - beta`` turns at
        ``r_r + sway_time r_r'`` [rad/s] (``r_r'`` the path heading's
        acceleration, clipped as for ``yaw_accel_feedforward``); without the second
        term the PD lags it by ``kd/kp`` times that rate.
    slip_filter : float
        With ``sideslip``: time constant [s] of a complementary filter on
        the sideslip (0: the measured slip as it is).  The slip is the
        quasi-steady one of the path's turn, ``-sway_time r_r``, plus the
        measured slip's deviation from it low-passed with this time
        constant: the fast part comes from the reference, free of the
        velocity estimate's noise (a noisy camera), and a mismatched
        m11/d22 is corrected at this pace.
    hold_radius : float
        Station keeping [m] (0: off): while the reference is at rest (slower
        than 0.01 m/s) and the LOS vector through the water
        ``v_r + kb e - v_c`` is shorter than ``kb * hold_radius`` (with no
        current: the robot is within ``hold_radius`` of the point), the yaw
        target is the path's last heading instead of the direction to the
        point, which swings round as the robot wanders millimetres about it.
        In a current the vector stays long and the robot keeps facing
        upstream.
    progress_distance : float
        Path following [m] (0: off, the reference runs on the clock): the
        reference runs on a path time whose rate the controller governs
        (`bsrtrack.kernels.tracking.progress_row`).  It slows from half this
        distance between the robot and the reference point and stops at it,
        so the reference waits for a robot that fell behind.  Needs the whole
        reference table (`bsrtrack.simulate`, `bsrtrack.simulate_batch`), not
        a row at a time.
    progress_heading : float
        With ``progress_distance``: heading error [rad] (to the yaw target)
        from half of which the path parameter slows, stopping at it, so the
        reference waits where the yaw authority cannot turn the heading in
        time (0: no heading condition).
    progress_catchup : float
        With ``progress_distance``: time constant [s] in which the path
        parameter makes up its lag on the clock once the robot is on track
        (0: it never catches up).
    progress_max : float
        With ``progress_distance``: the path parameter's largest rate against
        the clock (>= 1) while it catches up.
    """

    x: ChannelGains = field(default_factory=ChannelGains)
    y: ChannelGains = field(default_factory=ChannelGains)
    yaw: ChannelGains = field(default_factory=_yaw_defaults)
    eso: str = "zoh"
    eso_input: str = "applied"
    yaw_reference: str = "azimuth"
    los_gain: float = 0.15
    td_init: str = "measured"
    feedforward: bool = False
    sideslip: bool = False
    yaw_feedforward: bool = False
    yaw_priority: bool = False
    surge_gate: float = 0.0
    speed_margin: float = 0.0
    target_rate: float = 0.0
    yaw_brake: float = 0.0
    yaw_accel_feedforward: bool = False
    current_gain: float = 0.0
    current_max: float = 0.1
    sway_time: float = 0.5
    current_filter: float = 1.0
    slip_rate_feedforward: bool = False
    slip_filter: float = 0.0
    hold_radius: float = 0.0
    progress_distance: float = 0.0
    progress_heading: float = 0.0
    progress_catchup: float = 10.0
    progress_max: float = 1.5
    speed_gate: float = 0.0
    yaw_preview: float = 0.0
    approach_distance: float = 0.0
    approach_brake: float = 0.6
    approach_margin: float = 0.1
    approach_once: bool = False
    hold_estimate: bool = False
    approach_heading: float = 0.0
    reverse: bool = False

    compiled = True

    @property
    def reference_size(self):
        """Shortest reference form `CompiledController.step` accepts (2, 4 or 6).

        Feed-forward needs the reference acceleration (and yaw feed-forward
        the path heading rate derived from it); the line-of-sight yaw
        reference needs the velocity; the azimuth reading the position only.
        """
        if self.feedforward or self.yaw_feedforward:
            return 6
        return 4 if self.yaw_reference == "los" else 2

    def __post_init__(self):
        choice(self, "eso", tuple(ESO_METHODS))
        choice(self, "eso_input", tuple(_INPUTS))
        choice(self, "yaw_reference", tuple(YAW_MODES))
        choice(self, "td_init", tuple(_TD_INITS))
        nonnegative(self, "los_gain", "surge_gate", "speed_margin", "target_rate",
                    "current_gain", "sway_time", "current_filter", "slip_filter",
                    "hold_radius", "progress_distance", "progress_heading", "progress_catchup",
                    "speed_gate", "yaw_preview", "approach_distance", "approach_margin",
                    "approach_heading")
        if not 0.0 <= self.approach_brake <= 1.0:
            fail(self, "approach_brake", "must be a share of the yaw authority from 0 to 1",
                 self.approach_brake)
        finite(self, "yaw_preview")
        finite(self, "progress_distance", "progress_heading", "progress_catchup",
               "progress_max")
        if self.yaw_preview > 0.0 and self.progress_distance > 0.0:
            fail(self, "yaw_preview", "cannot be combined with progress_distance (the "
                 "preview reads the clock's table); set one of them to 0", self.yaw_preview)
        if self.progress_max < 1.0:
            fail(self, "progress_max", "must be >= 1 (the path parameter's largest rate "
                 "against the clock)", self.progress_max)
        positive(self, "current_max")
        nonnegative(self, "yaw_brake")
        if self.yaw_brake > 1.0:
            fail(self, "yaw_brake", "must be a share of the yaw authority from 0 to 1",
                 self.yaw_brake)
        if self.yaw_brake > 0.0 and self.yaw.feedback != "pd":
            fail(self, "yaw_brake", f"needs yaw.feedback = \"pd\" (yaw.feedback is "
                 f"{self.yaw.feedback!r}); set yaw_brake = 0 for the fal law", self.yaw_brake)

    def as_array(self, period, model=None):
        """Kernel parameter vector for control period ``period`` [s].

        ``model`` (the nominal plant) is not used: the ADRC needs only b0.
        """
        values = {"type": KC.TYPE_ADRC, "h": period, "eso_method": ESO_METHODS[self.eso],
                  "eso_input": _INPUTS[self.eso_input],
                  "yaw_mode": YAW_MODES[self.yaw_reference], "los_gain": self.los_gain,
                  "td_init": _TD_INITS[self.td_init], "feedforward": float(self.feedforward),
                  "sideslip": float(self.sideslip), "yaw_ff": float(self.yaw_feedforward),
                  "yaw_priority": float(self.yaw_priority), "surge_gate": self.surge_gate,
                  "speed_margin": self.speed_margin, "target_rate": self.target_rate,
                  "yaw_brake": self.yaw_brake,
                  "yaw_accel_ff": float(self.yaw_accel_feedforward),
                  "current_gain": self.current_gain, "current_max": self.current_max,
                  "sway_time": self.sway_time, "current_filter": self.current_filter,
                  "slip_rate_ff": float(self.slip_rate_feedforward),
                  "slip_filter": self.slip_filter, "hold_radius": self.hold_radius,
                  "progress_distance": self.progress_distance,
                  "progress_heading": self.progress_heading,
                  "progress_catchup": self.progress_catchup, "progress_max": self.progress_max,
                  "speed_gate": self.speed_gate, "yaw_preview": self.yaw_preview,
                  "approach_distance": self.approach_distance,
                  "approach_brake": self.approach_brake, "approach_margin": self.approach_margin,
                  "approach_once": float(self.approach_once),
                  "hold_estimate": float(self.hold_estimate), "reverse": float(self.reverse),
                  "approach_heading": self.approach_heading,
                  "plus": 0.0}  # set by adrc_configure
        for name in ("x", "y", "yaw"):
            for f, v in getattr(self, name).as_fields(period).items():
                values[f"{name}_{f}"] = v
        cp = K.ADRC_PARAMS.pack(values, np.zeros(KC.N_CTRL_PARAMS))
        K.adrc_configure(cp)
        return cp

    def make(self, thrusters=None, period=0.02, model=None, trajectory=None):
        """The controller object (`ADRCController`)."""
        return ADRCController(self, thrusters, period, model)


class ADRCController(CompiledController):
    """The X, Y and yaw ADRCs with the thrust allocator (see `CompiledController`)."""

    def __init__(self, config=None, thrusters=None, period=0.02, model=None):
        super().__init__(config or ADRCConfig(), thrusters, period, model)


def _plus_xy():
    return ChannelGains(r0=2.0, h0=0.3, kp=4.0, kd=4.0, wo=8.0, b0=0.25)


def _plus_yaw():
    # Sized to the 0.11 N m torque limit: wc = 0.5 rad/s, b0 = 1/m33.
    return ChannelGains(r0=3.5, h0=0.5, kp=0.25, kd=1.0, wo=2.0, b0=0.25)


@dataclass(frozen=True)
class ADRCPlusConfig(ADRCConfig):
    """ADRC+: the paper's framework with the options that make it precise.

    Same kernel and ESOs as `ADRCConfig`; the defaults turn on reference
    feed-forward (no TD lag), the line-of-sight yaw reference steered as a
    course with ESO sideslip compensation, yaw feed-forward of the path
    heading rate, yaw gains sized to the actuator limits, and ESOs fed the
    wrench the allocator actually delivers (anti-windup consistent with its
    scaling), and surge shaped to the yaw authority: no forward push while
    the heading is far from its target (``surge_gate``) or the robot is
    already faster than the reference (``speed_margin``); a yaw law
    aware of its 0.11 N m limit: the path heading's acceleration fed
    forward (``yaw_accel_feedforward``), the rate of the sideslip its
    compensation steers by (``slip_rate_feedforward``; the slip itself
    low-passed around its quasi-steady value, ``slip_filter``), a fixed
    heading while it holds a point (``hold_radius``) and large heading
    errors closed on a braking curve the propellers can follow
    (``yaw_brake``); and a current
    observer (``current_gain``) that steers the LOS course through the water
    with the rate of the course through the water as the yaw rate reference
    (docs/adrc-plus.md, "Following a current").  Each is an option:
    ``bsrtrack adrc-plus`` measures what each contributes.
    """

    x: ChannelGains = field(default_factory=_plus_xy)
    y: ChannelGains = field(default_factory=_plus_xy)
    yaw: ChannelGains = field(default_factory=_plus_yaw)
    yaw_reference: str = "los"
    los_gain: float = 0.1
    feedforward: bool = True
    sideslip: bool = True
    yaw_feedforward: bool = True
    surge_gate: float = 2.0
    speed_margin: float = 0.1
    yaw_brake: float = 0.3
    yaw_accel_feedforward: bool = True
    current_gain: float = 0.1
    slip_rate_feedforward: bool = True
    slip_filter: float = 1.0
    hold_radius: float = 0.015
