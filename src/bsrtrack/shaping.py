"""Reference shaping: an infeasible path made feasible before any controller sees it.

A path that asks for more yaw rate or yaw acceleration than the allocator
can deliver (`bsrtrack.trajectories.check_feasible`) is shaped, the same for
every controller, in two named steps:

1. **clothoid corners** (paths of lines and arcs: `bsrtrack.missions`): each
   corner's arc becomes a symmetric clothoid-arc-clothoid turn tangent to
   the same two legs, its curvature ramping at ``c = f a_max / V^2`` (the
   yaw acceleration ``dk/ds V^2`` then uses the fraction ``f`` =
   `SHAPING_FRACTION` of the bound ``a_max``, at the part's speed ``V``).
   A curvature step asks for an infinite yaw acceleration, which no slowing
   down short of a stop removes.  Where the turn does not fit on its legs
   the arc's radius shrinks, and where even a clothoid pair does not fit it
   is sharpened (the next step then slows there).
2. **local time-scaling**: the path is travelled on a warped clock,
   ``p(t) = base(tau(t))`` with ``dtau/dt = sigma(tau)`` in ``(0, 1]``:
   ``sigma = 1`` wherever the path is feasible, and where it is not
   ``sigma <= k r_max / |r|`` and ``sigma <= sqrt(k a_max / |r'|)`` (the
   rate scales with ``sigma``, the acceleration with ``sigma^2``), eased
   in and out at a bounded rate (``d sigma / dtau`` at most
   ``0.3 k a_max / |r|``, so the term ``r dsigma/dt`` stays small, and at
   most ``0.01 m/s^2`` of tangential acceleration).  The geometry stays the
   path's; only the straight legs before and after a tight turn keep their
   speed.  ``k`` starts at 0.75 and is lowered until the shaped path passes
   `check_feasible`.

A feasible path is returned as it is (its reference rows are bit for bit
the same).  `ShapingReport` says what was done: how much longer the mission
takes and how far the shaped path strays from the planned one.
"""

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from .kernels.reference import AXR, AYR, RR, VXR, VYR, XR, YR
from .trajectories import _Trajectory, check_feasible, violations, yaw_limits

__all__ = ["shape", "ShapingReport", "TimeWarped", "SHAPING_FRACTION"]

#: Fraction of the feasibility bound a shaped path aims at.
SHAPING_FRACTION = 0.9
_SIGMA_STEP = 0.05  # [s] grid of the clock's rate sigma(tau)
_TANGENTIAL = 0.01  # [m/s^2] largest tangential acceleration the clock's changes add


@dataclass(frozen=True)
class ShapingReport:
    """What shaping did to a path.

    Attributes
    ----------
    applied : bool
        False for a feasible path (returned unchanged).
    steps : tuple of str
        The steps applied, in order (``"clothoid corners"``, ``"local time-scaling"``).
    feasible : bool
        Whether the path handed to the controllers passes `check_feasible`.
    time_added : float
        How much longer the shaped mission takes [s]: for a path that ends,
        the difference of the end times; else how far the shaped clock lags
        behind at the end of the run.
    max_deviation : float
        Largest distance of the shaped path from the planned one [m].
    message : str
        One line: what was infeasible and what was done.
    """

    applied: bool = False
    steps: tuple = ()
    feasible: bool = True
    time_added: float = 0.0
    max_deviation: float = 0.0
    message: str = ""

    def as_dict(self):
        return {"applied": self.applied, "steps": list(self.steps), "feasible": self.feasible,
                "time_added_s": self.time_added, "max_deviation_m": self.max_deviation,
                "message": self.message}


@dataclass(frozen=True)
class TimeWarped(_Trajectory):
    """``base`` on a warped clock: ``p(t) = base(tau(t))``, ``dtau/dt = sigma``.

    ``sigma`` is piecewise linear in ``tau`` over the nodes ``tau_i = i step``
    (constant after the last), so between nodes ``sigma(t) = sigma_i e^{g (t
    - t_i)}`` with ``g`` the piece's slope and ``t(tau)`` is exact.  Velocity
    is ``v_b sigma`` and acceleration ``a_b sigma^2 + v_b g sigma``.
    """

    base: _Trajectory = None
    sigma: tuple = ()
    step: float = _SIGMA_STEP
    _nodes: tuple = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self):
        sig = np.asarray(self.sigma, dtype=float)
        g = np.diff(sig) / self.step
        flat = np.abs(g) < 1e-12
        dt = np.where(flat, self.step / sig[:-1],
                      np.log(sig[1:] / sig[:-1]) / np.where(flat, 1.0, g))
        t_nodes = np.concatenate([[0.0], np.cumsum(dt)])
        object.__setattr__(self, "_nodes", (sig, np.append(g, 0.0), t_nodes))

    def clock(self, t):
        """``(tau, sigma, g)`` at times ``t`` [s]: the base's time, its rate and
        ``d sigma / d tau``."""
        sig, g, t_nodes = self._nodes
        t = np.asarray(t, dtype=float)
        i = np.clip(np.searchsorted(t_nodes, t, side="right") - 1, 0, len(sig) - 1)
        gi, s0, dt = g[i], sig[i], t - t_nodes[i]
        flat = np.abs(gi) < 1e-12
        s = np.where(flat, s0, s0 * np.exp(np.where(flat, 0.0, gi) * dt))
        tau = i * self.step + np.where(flat, s0 * dt, (s - s0) / np.where(flat, 1.0, gi))
        return tau, s, gi

    def time_of(self, tau):
        """The time [s] the warped clock reaches base time ``tau`` [s]."""
        sig, g, t_nodes = self._nodes
        i = min(int(tau // self.step), len(sig) - 1)
        d = tau - i * self.step
        if abs(g[i]) < 1e-12:
            return float(t_nodes[i] + d / sig[i])
        return float(t_nodes[i] + math.log1p(g[i] * d / sig[i]) / g[i])

    def table(self, t):
        tau, s, g = self.clock(t)
        tab = self.base.table(tau)
        vx, vy = tab[:, VXR].copy(), tab[:, VYR].copy()
        tab[:, VXR], tab[:, VYR] = vx * s, vy * s
        tab[:, AXR] = tab[:, AXR] * s * s + vx * g * s
        tab[:, AYR] = tab[:, AYR] * s * s + vy * g * s
        tab[:, RR] *= s
        return tab

    @property
    def end_time(self):
        return self.time_of(self.base.end_time)


def _clock_rates(base, span, r_max, a_max, k):
    """``sigma`` at the nodes ``0, step, ..`` up to ``span`` [s] of base time (see the
    module's step 2)."""
    h = _SIGMA_STEP
    tau = np.arange(0.0, span + 2 * h, h)
    tab = base.table(tau)
    r = np.abs(tab[:, RR])
    rdot = np.abs(np.gradient(tab[:, RR], h))
    speed = np.hypot(tab[:, VXR], tab[:, VYR])
    with np.errstate(divide="ignore"):
        cap = np.minimum(1.0, np.minimum(k * r_max / r, np.sqrt(k * a_max / rdot)))
    from scipy.ndimage import minimum_filter1d
    cap = minimum_filter1d(cap, 7)  # the check samples between nodes: cover the neighbours
    slope = np.minimum(0.3 * k * a_max / np.maximum(r, 1e-3),
                       _TANGENTIAL / np.maximum(speed, 1e-3)) * h
    sig = cap.copy()
    for i in range(1, len(sig)):
        sig[i] = min(sig[i], sig[i - 1] + slope[i])
    for i in range(len(sig) - 2, -1, -1):
        sig[i] = min(sig[i], sig[i + 1] + slope[i])
    return np.maximum(sig, 1e-4)


def _deviation(planned, shaped, t_end):
    """Largest distance [m] of ``shaped``'s positions from ``planned``'s path over
    their first ``t_end`` [s] (both sampled at 2 mm of path or finer)."""
    from scipy.spatial import cKDTree
    def points(traj):
        t = np.arange(0.0, t_end + 0.01, 0.01)
        tab = traj.table(t)
        return tab[:, [XR, YR]]
    a, b = points(planned), points(shaped)
    return float(cKDTree(a).query(b)[0].max())


def shape(traj, duration, plant, thrusters, margin=0.8):
    """The path handed to every controller, and a `ShapingReport`.

    Parameters
    ----------
    traj : trajectory object
    duration : float
        Span of the run [s] (with any preview a predicting controller reads).
    plant, thrusters : BSRParams, ThrusterParams
        The robot as the controllers know it (its nominal model).
    margin : float
        Fraction of each yaw limit the path may use (`check_feasible`).

    Returns
    -------
    (trajectory, ShapingReport)
        ``traj`` itself when it is feasible.
    """
    from .trajectories import CsvTrajectory
    # A CSV path is equal to another of the same file name, whatever the file
    # held when it was read: never from the cache.
    run = _shape.__wrapped__ if isinstance(traj, CsvTrajectory) else _shape
    shaped, report = run(traj, float(duration), plant, thrusters, float(margin))
    return (shaped if report.applied else traj), report


@functools.lru_cache(maxsize=32)
def _shape(traj, duration, plant, thrusters, margin):
    # Cached: a protocol shapes each path once for all its cells and batches.
    ok, msg = check_feasible(traj, duration, plant, thrusters, margin)
    if ok:
        return None, ShapingReport()
    r_lim, a_lim = yaw_limits(plant, thrusters)
    r_max, a_max = margin * r_lim, margin * a_lim
    shaped, steps = traj, []
    if hasattr(traj, "clothoid_corners"):
        shaped = traj.clothoid_corners(lambda v: SHAPING_FRACTION * a_max / (v * v))
        steps.append("clothoid corners")
    geometric = shaped
    ok2 = check_feasible(shaped, duration, plant, thrusters, margin)[0]
    k = 0.75
    while not ok2 and k > 1e-3:
        shaped = TimeWarped(geometric, tuple(_clock_rates(geometric, duration, r_max, a_max, k)))
        ok2 = check_feasible(shaped, duration, plant, thrusters, margin)[0]
        k *= 0.7
    if shaped is not geometric:
        steps.append("local time-scaling")
    if hasattr(traj, "end_time"):
        t_end = max(traj.end_time, shaped.end_time)
        added = shaped.end_time - traj.end_time
    else:
        t_end = duration
        added = duration - float(shaped.clock(np.array([duration]))[0][0]) if isinstance(
            shaped, TimeWarped) else 0.0
    dev = _deviation(traj, geometric, t_end) if geometric is not traj else 0.0
    left = violations(shaped, duration, plant, thrusters, margin)
    text = (f"shaped ({', '.join(steps)}): {added:.1f} s longer, at most {1e3 * dev:.1f} mm "
            f"from the planned path, because {msg}")
    if left:
        text += f"; still infeasible: {left[0]}"
    return shaped, ShapingReport(True, tuple(steps), not left, float(added), dev, text)
