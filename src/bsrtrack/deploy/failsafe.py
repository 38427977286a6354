"""The failsafe state machine and the reference timing of the real-time loop.

`Supervisor` makes every decision of ``bsrtrack serve``: it is fed the
events the loop receives (a pose with its stamp, a watchdog tick, a robot
heartbeat, a start command, the timing of a reply) and returns the forces
to send.  It reads no clock and does no I/O, so ``bsrtrack replay`` feeds it
the logged events and gets the same forces bit for bit.

Modes: ``waiting`` (before the reference starts), ``tracking``, ``failsafe``
(one or more causes active), ``done`` (the scenario's duration is over).
Failsafe causes (`CAUSES`), each entered and left as documented in
docs/deploy.md:

``pose_timeout``
    no good pose for more than ``pose_timeout`` periods (checked by the
    watchdog at every period); left after ``recover_poses`` good poses.
``pose_invalid``
    a pose with a non-finite value, ``|x|`` or ``|y|`` beyond
    ``workspace``, or ``|psi| > 2 pi``; left after ``recover_poses`` good poses.
``pose_jump``
    a pose farther from the previous one than the robot can move in the
    time between their stamps (``max_speed dt + jump_margin``,
    ``max_yaw_rate dt + jump_margin_yaw``); left after ``recover_poses``
    consecutive consistent poses (a real relocation is accepted then).
``heartbeat_lost``
    no robot HEARTBEAT for ``heartbeat_timeout`` s; left at the next one.
``controller_error``
    the controller raised or returned a non-finite force; left after
    ``recover_poses`` good poses (the controller is re-initialised).
``deadline_overrun``
    the controller's own compute (the CPU time of the control step, not
    the time the reply waited for the processor) exceeded ``deadline``
    periods for ``overrun_limit`` consecutive replies; left at the next
    step within it.  It is advisory: the replies keep tracking with the
    controller's state (a late but correct command costs less than the safe
    output and a reset); it is reported (STATUSTEXT, HEARTBEAT state
    CRITICAL, the log) so that the machine's load can be dealt with.  A reply
    merely sent late (the loop was not scheduled) is counted, nothing more.

Pose stamps are checked against the receive clock: the smallest
``t_recv - stamp`` seen is the clocks' offset plus the least latency, and a
stamp more than ``stamp_ahead`` seconds ahead of it is refused (counted as
``ahead``; it could otherwise end the mission at once).  A robot clock that
steps (back at a reboot, or forward) makes every pose stale or ahead, so
``pose_timeout`` follows; ``recover_poses`` consecutive poses whose stamps
advance with the receive clock then relocate the time base: their stamps
are mapped onto the old clock and the mission goes on.

A lost pose (fewer than ``pose_timeout`` in a row) is no failsafe: the next
pose first steps the controller once per missed period on the last pose, as
the simulator's camera does on a dropout.

While any cause is active every reply (and, when no pose comes, one
watchdog message per period) carries the safe output: ``neutral``, every
propeller at ``f_static`` (zero net wrench, eq. 5-6), or ``off``, every
propeller at 0 N.  When the last cause clears, the controller is reset from
the current pose (ESOs and TDs at the pose, their rates at the velocity
fitted to the good poses of the last ``rate_window`` s, the disturbance
estimates at zero: no bump from stale estimates, none from a moving robot
seen as standing still) and the reference either continues on the pose
clock (``on_recovery = "resume"``, the default: the robot coasted on during
the safe output, and the reference it rejoins is where it would have been)
or resumes where it stopped (``"hold"``: the reference clock was held during
the failsafe; the robot is then about speed x outage ahead of it).
"""

import math
from dataclasses import asdict, dataclass

import numpy as np

from .._validate import choice, nonnegative, positive
from ..errors import ConfigError
from ..kernels.controllers import controller_diag
from ..kernels.outputs import DIAG_NAMES, O_DIAG, O_PSI_D

__all__ = ["CAUSES", "FailsafeConfig", "Supervisor", "Reply", "Transition"]

CAUSES = ("pose_timeout", "pose_invalid", "pose_jump", "heartbeat_lost", "controller_error",
          "deadline_overrun")
_POSE_CAUSES = ("pose_timeout", "pose_invalid", "pose_jump", "controller_error")
#: Causes that are reported but keep the controller tracking.
ADVISORY = ("deadline_overrun",)


@dataclass(frozen=True)
class FailsafeConfig:
    """Failsafe thresholds and actions (times in control periods unless said).

    Attributes
    ----------
    pose_timeout : float
        Periods without a good pose before ``pose_timeout``.
    recover_poses : int
        Consecutive good poses that end a pose failsafe.
    workspace : float
        Largest ``|x|``, ``|y|`` of a valid pose [m].
    max_speed : float
        Fastest the robot can move [m/s] (the paper's robot: about 0.15).
    max_yaw_rate : float
        Fastest it can turn [rad/s] (its torque limit allows about 0.46).
    jump_margin, jump_margin_yaw : float
        Allowance for camera noise [m], [rad] in the jump test.
    heartbeat_timeout : float
        Seconds without a robot HEARTBEAT before ``heartbeat_lost`` (0: off;
        armed by the first heartbeat).
    deadline : float
        Periods from receiving a pose to sending its reply (a later reply
        is counted as late); also the longest control step's CPU time.
    overrun_limit : int
        Consecutive control steps over ``deadline`` before ``deadline_overrun``.
    stamp_ahead : float
        Seconds a pose's stamp may be ahead of the receive clock (against
        the smallest ``t_recv - stamp`` seen) before it is refused.
    safe_output : {"neutral", "off"}
        Every propeller at ``f_static`` (zero net wrench), or at 0 N.
    rate_window : float
        Seconds of good poses whose least-squares velocity seeds the ADRC's
        observer and differentiator rates at a recovery (0: start at rest).
    on_recovery : {"resume", "hold"}
        Reference continued on the pose clock, or held during a failsafe and
        resumed where it stopped.
    """

    pose_timeout: float = 3.0
    recover_poses: int = 2
    workspace: float = 100.0
    max_speed: float = 1.0
    max_yaw_rate: float = 2.0
    jump_margin: float = 0.05
    jump_margin_yaw: float = 0.1
    heartbeat_timeout: float = 3.0
    deadline: float = 0.25
    overrun_limit: int = 5
    safe_output: str = "neutral"
    rate_window: float = 0.5
    on_recovery: str = "resume"
    stamp_ahead: float = 0.5

    def __post_init__(self):
        positive(self, "pose_timeout", "workspace", "max_speed", "max_yaw_rate", "deadline",
                 "stamp_ahead")
        nonnegative(self, "jump_margin", "jump_margin_yaw", "heartbeat_timeout", "rate_window")
        for name in ("recover_poses", "overrun_limit"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"FailsafeConfig.{name} must be an integer >= 1, got {value!r}")
        choice(self, "safe_output", ("neutral", "off"))
        choice(self, "on_recovery", ("resume", "hold"))

    def to_dict(self):
        return asdict(self)


@dataclass
class Transition:
    """A failsafe entry or exit: at ``t`` [s], of ``cause``, ``action`` "enter" or "exit".

    ``since`` is when the condition began (for the entry latency), ``detail``
    says what was seen.
    """

    t: float
    cause: str
    action: str
    since: float
    detail: str = ""

    @property
    def text(self):
        """The STATUSTEXT sent for it."""
        return f"FAILSAFE {self.action.upper()} {self.cause}"


@dataclass
class Reply:
    """Forces to send in answer to a pose (or a watchdog tick).

    ``tracking`` is False for the safe output.  ``t_ref`` [s] and
    ``reference`` (a reference row) are those the controller used.
    """

    stamp_us: int
    forces: np.ndarray
    tracking: bool
    mode: str
    active: tuple
    t_ref: float = math.nan
    reference: np.ndarray = None
    internals: dict = None


def _finite(values):
    return all(math.isfinite(v) for v in values)


class Supervisor:
    """Failsafe states, reference timing and the controller, driven by events.

    Parameters
    ----------
    scenario : Scenario
        Its compiled controller, thrusters, trajectory, duration and rate.
    config : FailsafeConfig
    start_on_command : bool
        Start the reference (t = 0) at `start` instead of the first good pose.
    start_at : float, optional
        Start it at the first good pose received at or after this time [s,
        the loop's clock].
    controller : object, optional
        Replaces the scenario's controller (``reset``/``step`` as
        `bsrtrack.ADRCController`); for tests.
    """

    def __init__(self, scenario, config=None, start_on_command=False, controller=None,
                 start_at=None):
        self.scenario = scenario
        self.config = config or FailsafeConfig()
        sim = scenario.simulation
        self.h = sim.period
        self.duration = sim.duration
        if controller is None:
            if not scenario.controller.compiled:
                raise ConfigError(
                    f"serve needs a compiled controller (adrc, adrc-plus, pid, smc, or nmpc "
                    f"with solver = \"rti\"), not {type(scenario.controller).__name__}"
                    + (f" with solver = {scenario.controller.solver!r}"
                       if hasattr(scenario.controller, "solver") else ""))
            controller = scenario.controller.make(scenario.thrusters, self.h,
                                                  scenario.nominal_model, scenario.trajectory)
        self.controller = controller
        self.trajectory = scenario.trajectory
        th = scenario.thrusters
        self.f_max = th.f_max
        level = th.f_static if self.config.safe_output == "neutral" else 0.0
        self.safe_forces = np.full(4, float(level))
        self.start_on_command = bool(start_on_command)
        self.start_at = start_at
        self.active = {}  # cause -> time entered
        self.transitions = []  # drained by the loop
        self.commanded = False
        self.started = False
        self.done = False
        self.t0_stamp = None
        self.held = 0.0  # reference time held during failsafes [s]
        self.last_t_ref = -self.h
        self.last_n = -1  # control period of the last step
        self.last_pose = None
        self.recent = []  # (stamp_us, x, y, psi) of the good poses of the last rate_window s
        self.last_stamp = None  # on the relocated time base [us]
        self.last_raw = 0  # as the robot stamped it (what replies echo) [us]
        self.prev_pose = None
        self.prev_stamp = None
        self.last_good_t = None
        self.last_heartbeat = None
        self.last_reply_t = None
        self.good_run = 0
        self.late_run = 0
        self.safe_due = False
        self.needs_reset = True
        self.offset = None  # smallest t_recv - stamp seen [s]
        self.shift_us = 0  # added to the robot's stamps since the last relocation [us]
        self.candidates = []  # (raw stamp, t) of refused poses that advance together
        self.notes = []  # one-line reports for the loop (time base relocations)
        self.counts = {"poses": 0, "stale": 0, "ahead": 0, "relocations": 0, "replies": 0,
                       "late": 0, "overruns": 0, "ticks": 0, "held_steps": 0}

    # --- state ------------------------------------------------------------
    @property
    def safe_causes(self):
        """The active causes that call for the safe output (all but `ADVISORY`)."""
        return [c for c in self.active if c not in ADVISORY]

    @property
    def mode(self):
        """``waiting``, ``tracking``, ``failsafe`` or ``done``."""
        if self.done:
            return "done"
        if self.safe_causes:
            return "failsafe"
        return "tracking" if self.started else "waiting"

    def _enter(self, t, cause, since, detail=""):
        self.good_run = 0
        if cause not in self.active:
            self.active[cause] = t
            # The safe output goes out with the next reply or tick.
            self.safe_due = self.safe_due or cause not in ADVISORY
            self.transitions.append(Transition(t, cause, "enter", since, detail))

    def _exit(self, t, cause, detail=""):
        if cause in self.active:
            since = self.active.pop(cause)
            self.transitions.append(Transition(t, cause, "exit", since, detail))
            if cause not in ADVISORY and not self.safe_causes:
                self.needs_reset = True

    def _safe(self, stamp_us, t):
        self.last_reply_t = t
        self.safe_due = False
        return Reply(stamp_us, self.safe_forces.copy(), False, self.mode,
                     tuple(sorted(self.active)))

    # --- events -----------------------------------------------------------
    def start(self, t):
        """A start command (MAV_CMD_MISSION_START) at ``t`` [s]."""
        self.commanded = True

    def heartbeat(self, t):
        """A robot HEARTBEAT received at ``t`` [s]."""
        self.last_heartbeat = t
        self._exit(t, "heartbeat_lost")

    def expiry(self):
        """The next time [s] at which a `tick` could enter a failsafe (inf: none).

        The loop ticks then as well as once per period, so a timeout is
        detected when it expires, not up to a period later.
        """
        cfg = self.config
        t = math.inf
        if self.last_good_t is not None and "pose_timeout" not in self.active and not self.done:
            t = self.last_good_t + cfg.pose_timeout * self.h
        if (cfg.heartbeat_timeout > 0 and self.last_heartbeat is not None
                and "heartbeat_lost" not in self.active):
            t = min(t, self.last_heartbeat + cfg.heartbeat_timeout)
        return t

    def tick(self, t):
        """The watchdog at ``t`` [s], once per control period.

        Returns the safe output when a failsafe was entered since the last
        reply (``safe_due``), then whenever nothing was sent in the last
        period; else None (the robot holds the last command).  The loop
        ticks at once after a reply whose timing entered ``deadline_overrun``.
        """
        if self.done:
            return None
        self.counts["ticks"] += 1
        cfg = self.config
        if self.last_good_t is not None and "pose_timeout" not in self.active:
            limit = self.last_good_t + cfg.pose_timeout * self.h
            if t > limit:
                self._enter(t, "pose_timeout", limit,
                            f"no good pose for {t - self.last_good_t:.3f} s")
        if cfg.heartbeat_timeout > 0 and self.last_heartbeat is not None:
            limit = self.last_heartbeat + cfg.heartbeat_timeout
            if t > limit:
                self._enter(t, "heartbeat_lost", limit)
        if self.safe_causes and (self.safe_due or self.last_reply_t is None
                                 or t - self.last_reply_t >= 0.999 * self.h):
            return self._safe(self.last_raw, t)
        return None

    def sent(self, t_recv, t_sent, cpu=None):
        """Timing of the reply to the pose received at ``t_recv`` [s], sent at ``t_sent``.

        ``cpu`` [s, the loop's clock] is the control step's own compute (the
        thread's CPU time); None takes ``t_sent - t_recv``.  A late reply is
        counted; only compute over the deadline ``overrun_limit`` times in a
        row enters the (advisory) ``deadline_overrun``.
        """
        self.counts["replies"] += 1
        cfg = self.config
        limit = cfg.deadline * self.h
        if t_sent - t_recv > limit:
            self.counts["late"] += 1
        if (t_sent - t_recv if cpu is None else cpu) > limit:
            self.counts["overruns"] += 1
            self.late_run += 1
            if self.late_run >= cfg.overrun_limit:
                # Knowable only once the reply has left: the condition starts then.
                self._enter(t_sent, "deadline_overrun", t_sent,
                            f"{self.late_run} control steps over {cfg.deadline:g} periods")
        else:
            self.late_run = 0
            self._exit(t_sent, "deadline_overrun")

    def pose(self, t, stamp_us, pose):
        """A pose ``(x, y, psi)`` [m, m, rad] stamped ``stamp_us`` [us], received at ``t``.

        Returns the `Reply` to send, or None for a stale pose (not newer
        than the last one, or in a control period already stepped) or once
        done.  The control period is ``round(t_ref / h)``; when periods were
        skipped (lost poses, fewer than ``pose_timeout``), the controller is
        first stepped once for each on the last pose, so that its observers
        keep one step per period.
        """
        if self.done:
            return None
        self.counts["poses"] += 1
        cfg = self.config
        raw = int(stamp_us)
        stamp_us = raw + self.shift_us
        stale = self.last_stamp is not None and stamp_us <= self.last_stamp
        ahead = (self.offset is not None
                 and t - stamp_us * 1e-6 < self.offset - cfg.stamp_ahead)
        if stale or ahead:
            self.counts["stale" if stale else "ahead"] += 1
            if not self._relocate(t, raw):
                return None
            stamp_us = raw + self.shift_us
        self.candidates.clear()
        self.last_stamp, self.last_raw = stamp_us, raw
        d = t - stamp_us * 1e-6
        self.offset = d if self.offset is None else min(self.offset, d)
        x, y, psi = (float(v) for v in pose)
        if not (_finite((x, y, psi)) and abs(x) <= cfg.workspace and abs(y) <= cfg.workspace
                and abs(psi) <= 2 * math.pi):
            self._enter(t, "pose_invalid", t, f"pose ({x}, {y}, {psi})")
            return self._safe(raw, t)
        prev, prev_stamp = self.prev_pose, self.prev_stamp
        self.prev_pose, self.prev_stamp = (x, y, psi), stamp_us
        if prev is not None:
            dt = (stamp_us - prev_stamp) * 1e-6
            dist = math.hypot(x - prev[0], y - prev[1])
            dpsi = abs(math.remainder(psi - prev[2], 2 * math.pi))
            if (dist > cfg.max_speed * dt + cfg.jump_margin
                    or dpsi > cfg.max_yaw_rate * dt + cfg.jump_margin_yaw):
                self._enter(t, "pose_jump", t,
                            f"moved {dist:.3f} m, {dpsi:.3f} rad in {dt:.3f} s")
                return self._safe(raw, t)
        self.last_good_t = t
        self.good_run += 1
        self.recent.append((stamp_us, x, y, psi))
        while len(self.recent) > 1 and (stamp_us - self.recent[0][0]) * 1e-6 > cfg.rate_window:
            self.recent.pop(0)
        if self.good_run >= cfg.recover_poses:
            for cause in _POSE_CAUSES:
                self._exit(t, cause)
        if self.safe_causes:
            return self._safe(raw, t)
        if not self.started:
            if (self.start_on_command and not self.commanded) or (
                    self.start_at is not None and t < self.start_at):
                return self._safe(raw, t)
            self.started = True
            self.t0_stamp = stamp_us
            self.needs_reset = True
        t_ref = (stamp_us - self.t0_stamp) * 1e-6 - self.held
        if self.needs_reset and cfg.on_recovery == "hold" and t_ref > self.last_t_ref + self.h:
            # Resume the reference one period after the last one tracked.
            self.held += t_ref - (self.last_t_ref + self.h)
            t_ref = (stamp_us - self.t0_stamp) * 1e-6 - self.held
        if t_ref > self.duration - 0.5 * self.h:
            self.done = True
            return self._safe(raw, t)
        n = round(t_ref / self.h)  # the control period this pose belongs to
        if not self.needs_reset and n <= self.last_n:
            self.counts["stale"] += 1  # a second pose in a period already stepped
            return None
        ctrl = self.controller
        try:
            if self.needs_reset:
                ctrl.reset((x, y, psi), self.trajectory.table(np.array([t_ref]))[0])
                self._seed_rates()
            else:
                # Periods whose pose never came: step on the last pose, as the
                # simulator's camera does on a dropout, so the observers and
                # differentiators keep advancing one period per step.
                for m in range(self.last_n + 1, n):
                    tm = t_ref - (n - m) * self.h
                    ctrl.step(tm, self.last_pose, self.trajectory.table(np.array([tm]))[0])
                    self.counts["held_steps"] += 1
            ref = self.trajectory.table(np.array([t_ref]))[0]
            forces = np.asarray(ctrl.step(t_ref, (x, y, psi), ref), dtype=np.float64)
            if forces.shape != (4,) or not _finite(forces):
                raise ValueError(f"forces {forces!r}")
        except Exception as exc:  # any controller failure is a failsafe, never a crash
            self.needs_reset = True
            self._enter(t, "controller_error", t, f"{type(exc).__name__}: {exc}")
            return self._safe(raw, t)
        self.needs_reset = False
        self.last_t_ref, self.last_n, self.last_pose = t_ref, n, (x, y, psi)
        self.last_reply_t = t
        return Reply(raw, forces.copy(), True, self.mode, tuple(sorted(self.active)),
                     t_ref, ref, self._internals())

    def _relocate(self, t, raw):
        """Whether the refused pose ``raw`` [us] at ``t`` relocates the time base.

        It does when it is the ``recover_poses``-th in a row whose stamps
        advance like the receive clock (within ``stamp_ahead``) while
        ``pose_timeout`` is active: the robot's clock has stepped.  The new
        stamps are then mapped onto the old time base at the receive clock.
        """
        cfg = self.config
        if self.candidates:
            r0, t0 = self.candidates[-1]
            dt = (raw - r0) * 1e-6
            if not 0 < dt <= (t - t0) + cfg.stamp_ahead:
                self.candidates.clear()
        self.candidates.append((raw, t))
        if "pose_timeout" not in self.active or len(self.candidates) < cfg.recover_poses:
            return False
        want = int(round((t - self.offset) * 1e6))
        old = self.shift_us
        self.shift_us = max(want, self.last_stamp + 1) - raw
        # The earlier candidates, on the new base, start the jump test's history.
        self.prev_pose, self.prev_stamp = None, None
        self.counts["relocations"] += 1
        self.notes.append(f"robot clock stepped by {(old - self.shift_us) * 1e-6:+.3f} s: "
                          "time base relocated")
        return True

    def velocity(self):
        """Least-squares ``(vx, vy, r)`` [m/s, m/s, rad/s] of the recent good poses
        (zeros with fewer than two)."""
        if len(self.recent) < 2:
            return 0.0, 0.0, 0.0
        a = np.array(self.recent, dtype=np.float64)
        t = (a[:, 0] - a[-1, 0]) * 1e-6
        psi = a[-1, 3] + np.remainder(a[:, 3] - a[-1, 3] + np.pi, 2 * np.pi) - np.pi
        tc = t - t.mean()
        den = float(tc @ tc)
        if den <= 0.0:
            return 0.0, 0.0, 0.0
        return tuple(float(tc @ (c - c.mean()) / den) for c in (a[:, 1], a[:, 2], psi))

    def _seed_rates(self):
        """Start the controller's observer rates at the robot's velocity (bumpless recovery).

        `bsrtrack.contract.CompiledController.seed_rates`: the ADRC's ESOs and
        X/Y TDs (``td_init = "measured"``) take the fitted world-frame velocity
        and yaw rate; other controllers keep their own reset.
        """
        seed = getattr(self.controller, "seed_rates", None)
        if seed is None or not self.started:
            return
        seed(*self.velocity())

    def _internals(self):
        ctrl = self.controller
        out = getattr(ctrl, "output", None)
        if out is None or not hasattr(ctrl, "params"):
            return None
        controller_diag(ctrl.state, ctrl.params, out)
        tu_d, tr_d = ctrl.demanded_wrench
        tu, tr = ctrl.applied_wrench
        vals = {"tau_u_dem": tu_d, "tau_r_dem": tr_d, "tau_u": tu, "tau_r": tr,
                "scale": ctrl.scale, "psi_d": out[O_PSI_D]}
        vals.update(zip(DIAG_NAMES, out[O_DIAG:O_DIAG + len(DIAG_NAMES)], strict=True))
        return {k: float(v) for k, v in vals.items()}
