"""External disturbances: Table I forces, ocean current, waves, step and impulse forces.

All of them compose: the configured terms add up.  Randomness comes from
counter-based streams keyed by the run's seed (one for the forces, one for
the current), so a run is the same whatever else is simulated alongside.
"""

from dataclasses import dataclass, field

import numpy as np

from ._validate import choice, fail, finite, integer, length, nonnegative, positive
from .kernels import environment as E

__all__ = ["Current", "Wave", "ForceEvent", "Disturbance", "MAX_HOLD"]

#: Largest ``disturbance.hold`` [control periods]; a hold longer than the run
#: is one draw for the whole run.
MAX_HOLD = 2**53


@dataclass(frozen=True)
class Current:
    """Ocean current in the world frame, entering through the relative velocity.

    Attributes
    ----------
    velocity : tuple
        Mean current ``(vcx, vcy)`` [m/s].
    gm_sigma : float
        Standard deviation of a first-order Gauss-Markov fluctuation added
        on each axis [m/s] (0: constant current).
    gm_tau : float
        Its correlation time [s].
    """

    velocity: tuple = (0.0, 0.0)
    gm_sigma: float = 0.0
    gm_tau: float = 30.0

    def __post_init__(self):
        finite(self, "velocity")
        length(self, "velocity", 2, "2 numbers [vcx, vcy]")
        nonnegative(self, "gm_sigma")
        positive(self, "gm_tau")


@dataclass(frozen=True)
class Wave:
    """Sinusoidal wave forcing ``amplitude_i sin(omega t + phase)``.

    Attributes
    ----------
    amplitude : tuple
        ``(surge [N], sway [N], yaw [N m])``.
    omega : float
        Angular frequency [rad/s] (0: off).
    phase : float
        [rad].
    """

    amplitude: tuple = (0.0, 0.0, 0.0)
    omega: float = 0.0
    phase: float = 0.0

    def __post_init__(self):
        finite(self, "amplitude", "omega", "phase")
        length(self, "amplitude", 3, "3 numbers [surge, sway, yaw]")


@dataclass(frozen=True)
class ForceEvent:
    """A step force from time ``t`` on, or an impulse force over ``[t, t + duration)``.

    Attributes
    ----------
    kind : {"step", "impulse"}
    t : float
        Start [s].
    duration : float
        Impulse length [s] (at least one control period takes effect).
    tau : tuple
        ``(surge [N], sway [N], yaw [N m])``.
    """

    kind: str = "step"
    t: float = 0.0
    duration: float = 0.02
    tau: tuple = (0.0, 0.0, 0.0)

    def __post_init__(self):
        choice(self, "kind", ("step", "impulse"))
        finite(self, "t", "tau")
        nonnegative(self, "duration")
        length(self, "tau", 3, "3 numbers [surge, sway, yaw]")


@dataclass(frozen=True)
class Disturbance:
    """Everything that pushes the robot besides its propellers.

    Attributes
    ----------
    tau_u, tau_v : float
        Table I uniform force amplitudes [N]: ``tau_d = amp (rand - 0.5)``,
        i.e. uniform on [-amp/2, amp/2).  Table I's formula is used as
        printed; the text's "variance of 0.1" would be a different (and much
        larger) amplitude (docs/paper-notes.md).
    tau_r : float
        Yaw amplitude [N m].
    hold : int
        Control periods each uniform draw is held for (1: redrawn every 20 ms).
    kind : {"uniform", "none"}
        "none" switches the uniform forces off (the other terms stay).
    current : Current
    wave : Wave
    events : tuple of ForceEvent
        At most 8.
    """

    tau_u: float = 0.1
    tau_v: float = 0.1
    tau_r: float = 0.008
    hold: int = 1
    kind: str = "uniform"
    current: Current = field(default_factory=Current)
    wave: Wave = field(default_factory=Wave)
    events: tuple = ()

    def __post_init__(self):
        nonnegative(self, "tau_u", "tau_v", "tau_r")
        choice(self, "kind", ("uniform", "none"))
        # The kernel keeps hold in a float64 vector: exact up to 2**53.
        integer(self, "hold", 1, MAX_HOLD)
        if len(self.events) > E.MAX_EVENTS:
            fail(self, "events", f"must be at most {E.MAX_EVENTS} events", len(self.events))

    def as_array(self):
        """Kernel vector (``bsrtrack.kernels.environment``)."""
        amp = (self.tau_u, self.tau_v, self.tau_r) if self.kind == "uniform" else (0.0,) * 3
        events = np.zeros((E.MAX_EVENTS, E.N_EVENT))
        for i, ev in enumerate(self.events):
            events[i] = E.EVENT.pack({
                "kind": E.EVENT_STEP if ev.kind == "step" else E.EVENT_IMPULSE,
                "t0": ev.t, "duration": ev.duration,
                "tu": ev.tau[0], "tv": ev.tau[1], "tr": ev.tau[2]})
        (cx, cy), (wu, wv, wr) = self.current.velocity, self.wave.amplitude
        return E.DISTURBANCE.pack({
            "amp_u": amp[0], "amp_v": amp[1], "amp_r": amp[2], "hold": self.hold,
            "cur_x": cx, "cur_y": cy, "gm_sigma": self.current.gm_sigma,
            "gm_tau": self.current.gm_tau, "wave_u": wu, "wave_v": wv, "wave_r": wr,
            "wave_omega": self.wave.omega, "wave_phase": self.wave.phase,
            "n_events": len(self.events), "events": events.ravel()})
