"""Reference trajectories with analytic position, velocity and acceleration.

Each kind is a frozen dataclass whose ``table(t)`` gives the reference rows
(``bsrtrack.kernels.reference``: position, velocity, acceleration, path
heading and its rate) at the times ``t``; the simulator samples it at the
control instants.  Kinds by their name in scenario files: ``straight``,
``circle``, ``figure-eight``, ``sinusoid``, ``waypoints`` and ``csv``, and
the missions of `bsrtrack.missions` (``route``, ``lawnmower``, ``polygon``,
``station``, ``mission``).
"""

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._refbase import (  # noqa: F401  (re-exported)
    MAX_COORDINATE,
    _check_points,
    _Trajectory,
    reference_table,
    trapezoid,
)
from ._validate import finite, length, nonnegative, positive
from .errors import ConfigError
from .kernels.reference import AXR, AYR, PSIR, RR, VXR, VYR

__all__ = ["Straight", "Circle", "FigureEight", "Sinusoid", "Waypoints", "CsvTrajectory",
           "TRAJECTORIES", "reference_table", "TimeScaled", "yaw_limits", "check_feasible",
           "feasible_or_scaled", "violations", "Violation", "trapezoid"]


def _check_pair(obj, name):
    length(obj, name, 2, "[x, y] (2 numbers)")
    _check_points(getattr(obj, name), f"{type(obj).__name__}.{name}")


@dataclass(frozen=True)
class Straight(_Trajectory):
    """Straight line from ``start`` [m] at ``heading`` [rad] and ``speed`` [m/s].

    Defaults: the paper's Section IV-A (start (-2, -2), pi/4, 0.15 m/s).
    """

    start: tuple = (-2.0, -2.0)
    heading: float = math.pi / 4
    speed: float = 0.15

    def __post_init__(self):
        finite(self, "start", "heading")
        nonnegative(self, "speed")
        _check_pair(self, "start")

    def table(self, t):
        t = np.asarray(t, dtype=float)
        vx, vy = self.speed * math.cos(self.heading), self.speed * math.sin(self.heading)
        z = np.zeros_like(t)
        return reference_table(self.start[0] + vx * t, self.start[1] + vy * t, z + vx, z + vy,
                               z, z)


@dataclass(frozen=True)
class Circle(_Trajectory):
    """Circle of ``radius`` [m] about ``center`` [m], angular rate ``omega`` [rad/s]
    (counter-clockwise when positive), at polar angle ``phase`` [rad] at t = 0.

    Defaults: the paper's Section IV-B (centre (0, 0), R = 1 m, 0.1 rad/s,
    starting at (1, 0)).
    """

    center: tuple = (0.0, 0.0)
    radius: float = 1.0
    omega: float = 0.1
    phase: float = 0.0

    def __post_init__(self):
        finite(self, "center", "omega", "phase")
        positive(self, "radius")
        _check_pair(self, "center")

    def table(self, t):
        ang = self.omega * np.asarray(t, dtype=float) + self.phase
        c, s = np.cos(ang), np.sin(ang)
        rad, om = self.radius, self.omega
        return reference_table(self.center[0] + rad * c, self.center[1] + rad * s,
                               -rad * om * s, rad * om * c, -rad * om * om * c, -rad * om * om * s)


@dataclass(frozen=True)
class FigureEight(_Trajectory):
    """Figure-eight (lemniscate of Gerono): ``x = cx + a sin(w t)``,
    ``y = cy + (a/2) sin(2 w t)``; ``center`` is ``(cx, cy)`` [m], ``size`` is ``a`` [m],
    ``omega`` is ``w`` [rad/s]."""

    center: tuple = (0.0, 0.0)
    size: float = 1.5
    omega: float = 0.05

    def __post_init__(self):
        finite(self, "center", "omega")
        positive(self, "size")
        _check_pair(self, "center")

    def table(self, t):
        t = np.asarray(t, dtype=float)
        a, w = self.size, self.omega
        s1, c1 = np.sin(w * t), np.cos(w * t)
        s2, c2 = np.sin(2 * w * t), np.cos(2 * w * t)
        return reference_table(self.center[0] + a * s1, self.center[1] + 0.5 * a * s2,
                               a * w * c1, a * w * c2, -a * w * w * s1, -2 * a * w * w * s2)


@dataclass(frozen=True)
class Sinusoid(_Trajectory):
    """A sine wave of ``amplitude`` [m] and ``wavelength`` [m] about a straight
    line from ``start`` at ``heading`` [rad], advancing at ``speed`` [m/s] along it."""

    start: tuple = (-2.0, -2.0)
    heading: float = math.pi / 4
    speed: float = 0.1
    amplitude: float = 0.5
    wavelength: float = 4.0

    def __post_init__(self):
        finite(self, "start", "heading", "amplitude")
        nonnegative(self, "speed")
        positive(self, "wavelength")
        _check_pair(self, "start")

    def table(self, t):
        t = np.asarray(t, dtype=float)
        k = 2 * math.pi / self.wavelength
        V, A = self.speed, self.amplitude
        s = V * t
        lat, dlat, ddlat = A * np.sin(k * s), A * k * V * np.cos(k * s), -A * (k * V) ** 2 * np.sin(k * s)
        c, sn = math.cos(self.heading), math.sin(self.heading)
        z = np.zeros_like(t)
        return reference_table(self.start[0] + s * c - lat * sn, self.start[1] + s * sn + lat * c,
                               V * c - dlat * sn + z, V * sn + dlat * c, -ddlat * sn, ddlat * c)


def _spline(x, y, what, bc_type="natural"):
    try:
        from scipy.interpolate import CubicSpline
    except ImportError:  # pragma: no cover - scipy is a dependency
        raise ConfigError(f"{what} trajectories need scipy: pip install scipy") from None
    return CubicSpline(x, y, axis=0, bc_type=bc_type)


@dataclass(frozen=True)
class Waypoints(_Trajectory):
    """A smooth (C2 cubic spline) path through ``points`` ``[[x, y], ...]`` [m],
    travelled at ``speed`` [m/s] with acceleration ``accel`` [m/s^2] at the
    start and the end (trapezoidal speed profile), then held at the last point.

    The spline is re-parameterised by arc length, so the speed along the path
    is the profile's; velocity and acceleration follow by the chain rule.
    """

    points: tuple = ((0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0))
    speed: float = 0.1
    accel: float = 0.02
    _geom: tuple = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self):
        try:
            pts = np.asarray(self.points, dtype=float)
        except ValueError:
            pts = np.zeros(0)  # ragged
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2 or not np.isfinite(pts).all():
            raise ConfigError(f"trajectory.points must be at least two [x, y] pairs, got {self.points!r}")
        _check_points(pts, "trajectory.points")
        if np.any(np.hypot(*np.diff(pts, axis=0).T) <= 0):
            raise ConfigError("trajectory.points: consecutive waypoints must differ")
        positive(self, "speed", "accel")
        object.__setattr__(self, "points", tuple(map(tuple, pts.tolist())))
        chord = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
        sp = _spline(chord, pts, "waypoints")
        u = np.linspace(0, chord[-1], 4000)
        dp = sp(u, 1)
        seg = np.hypot(dp[:, 0], dp[:, 1])
        arc = np.concatenate([[0.0], np.cumsum(0.5 * (seg[1:] + seg[:-1]) * np.diff(u))])
        object.__setattr__(self, "_geom", (sp, u, arc))

    @property
    def length(self):
        """Path length [m]."""
        return float(self._geom[2][-1])

    def _profile(self, t):
        return trapezoid(t, self.length, self.speed, self.accel)[:3]

    def table(self, t):
        sp, u_grid, arc = self._geom
        s, ds, dds = self._profile(np.asarray(t, dtype=float))
        u = np.interp(s, arc, u_grid)
        p, d1, d2 = sp(u), sp(u, 1), sp(u, 2)
        n1 = np.maximum(np.hypot(d1[:, 0], d1[:, 1]), 1e-12)
        du = 1.0 / n1  # du/ds
        ddu = -np.einsum("ij,ij->i", d1, d2) / n1 ** 4  # d2u/ds2
        tang = d1 * du[:, None]  # dP/ds
        curv = d2 * (du ** 2)[:, None] + d1 * ddu[:, None]  # d2P/ds2
        vel = tang * ds[:, None]
        acc = curv * (ds ** 2)[:, None] + tang * dds[:, None]
        return reference_table(p[:, 0], p[:, 1], vel[:, 0], vel[:, 1], acc[:, 0], acc[:, 1])


@dataclass(frozen=True)
class CsvTrajectory(_Trajectory):
    """A trajectory read from a CSV file with a header ``t, x, y`` and optionally
    ``psi`` [s, m, m, rad]; interpolated by C2 cubic splines in time.

    ``path`` is relative to the scenario file.  Times must increase
    strictly; after the last one the reference holds the last point.  Where
    consecutive samples repeat a position the robot is stopped: the
    reference holds that point with zero velocity, the splines of the moving
    stretches on either side come to rest there (first derivative zero), and
    the path heading stays the last moving one through the stop.  At the
    file's first and last samples the splines are not-a-knot (the end
    derivatives follow from the samples, one-sided, rather than being set to
    zero), so a file sampled from a smooth path has that path's acceleration
    at its ends.  A ``psi`` column, when present, replaces the velocity
    direction as the path heading.
    """

    path: str = "trajectory.csv"
    _data: tuple = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self):
        p = Path(self.path)
        if not p.is_file():
            raise ConfigError(f"trajectory.path: CSV file {self.path!r} does not exist")
        try:
            data, header = _read_csv(p, self.path)
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"trajectory.path: cannot read {self.path!r}: {exc}") from None
        except csv.Error as exc:  # a field over csv's 131,072-character limit, a stray NUL
            raise ConfigError(f"{self.path}: not a CSV of numbers ({exc})") from None
        if data.ndim != 2 or data.shape[0] < 2 or data.shape[1] != len(header):
            raise ConfigError(f"{self.path}: need at least two rows of {len(header)} numbers")
        _check_points(data[:, 1:3], f"{self.path}: x and y")
        if not np.isfinite(data).all() or np.abs(data[:, 0]).max() > 1e9:
            raise ConfigError(f"{self.path}: values must be finite, times within +-1e9 s")
        if np.any(np.diff(data[:, 0]) <= 0):
            raise ConfigError(f"{self.path}: times in column t must increase strictly")
        object.__setattr__(self, "_data", (data, _moving_splines(data[:, 0], data[:, 1:3])))

    def table(self, t):
        data, (starts, splines) = self._data
        t = np.asarray(t, dtype=float)
        tc = np.clip(t, data[0, 0], data[-1, 0])
        p = np.empty((len(t), 2))
        v, a = np.zeros((len(t), 2)), np.zeros((len(t), 2))
        # Interval j of the samples; a stop (a repeated position) has no spline.
        j = np.clip(np.searchsorted(data[:, 0], tc, side="right") - 1, 0, len(data) - 2)
        seg = np.searchsorted(starts, j, side="right") - 1
        for i in np.unique(seg):
            m = seg == i
            sp = splines[i]
            if sp is None:
                p[m] = data[j[m], 1:3]
            else:
                p[m], v[m], a[m] = sp(tc[m]), sp(tc[m], 1), sp(tc[m], 2)
        after = (t > data[-1, 0])[:, None]
        v = np.where(after, 0.0, v)
        a = np.where(after, 0.0, a)
        tab = reference_table(p[:, 0], p[:, 1], v[:, 0], v[:, 1], a[:, 0], a[:, 1])
        moving = v[:, 0] ** 2 + v[:, 1] ** 2 > 1e-18
        if moving.any() and not moving[0]:  # resting before it first moves: that heading
            tab[:np.argmax(moving), PSIR] = tab[np.argmax(moving), PSIR]
        if data.shape[1] == 4:
            tab[:, PSIR] = np.interp(tc, data[:, 0], np.unwrap(data[:, 3]))
            tab[:, PSIR] = (tab[:, PSIR] + np.pi) % (2 * np.pi) - np.pi
            tab[:, RR] = np.where(after[:, 0], 0.0, np.gradient(np.unwrap(tab[:, PSIR]), t)
                                  if len(t) > 1 else 0.0)
        return tab


#: Peak memory of reading a CSV trajectory, per line of the file [bytes]: its
#: numbers (32 for t, x, y, psi) and the splines through them, whose
#: construction peaks at 279 per sample (scipy's ``CubicSpline``, measured with
#: tracemalloc over 6e5 samples) and keeps 110.  ``CsvTrajectory`` refuses a
#: file whose lines times this exceed the free memory, before it parses one.
CSV_BYTES_PER_LINE = 350


def _count_lines(path):
    """Lines of the file at ``path``: its ``\\n`` (or, for old Mac files, ``\\r``),
    and one more when the last has none; read in 1 MiB blocks."""
    nl = cr = 0
    last = b"\n"
    with open(path, "rb") as fh:
        while block := fh.read(1 << 20):
            nl += block.count(b"\n")
            cr += block.count(b"\r")
            last = block[-1:]
    return max(nl, cr) + (last not in (b"\n", b"\r"))


def _read_csv(p, name):
    """The numbers of the CSV trajectory at ``p`` (rows of t, x, y[, psi]) and its header.

    Checks the memory the whole load needs (`CSV_BYTES_PER_LINE` per line)
    before parsing, then parses the rows one at a time into one preallocated
    float array: no list of rows or of Python floats is ever held (a 33 MB
    file held 0.4 GB that way).
    """
    from ._memory import free_bytes, gib
    lines = _count_lines(p)
    need, avail = CSV_BYTES_PER_LINE * lines, free_bytes()
    if need > avail:
        raise ConfigError(f"trajectory.path: {name!r} has {lines:,} lines, reading it needs "
                          f"{gib(need)}, {gib(avail)} is free: resample the trajectory "
                          "more coarsely")
    with p.open(newline="", encoding="utf-8-sig") as fh:
        reader = csv.reader(fh)
        header = [h.strip().lower() for h in next(reader, [])]
        if header[:3] != ["t", "x", "y"] or len(header) not in (3, 4) or (
                len(header) == 4 and header[3] != "psi"):
            raise ConfigError(f"{name}: the header must be 't,x,y' or 't,x,y,psi', "
                              f"got {','.join(header)!r}")
        data = np.empty((lines, len(header)))
        k = 0
        for i, row in enumerate(reader, 2):
            if not row:
                continue
            if len(row) != len(header):
                raise ConfigError(f"{name}: line {i} has {len(row)} values, the header "
                                  f"{len(header)}")
            if k == len(data):  # lone \r and \n mixed: more rows than either counts
                data = np.concatenate([data, np.empty_like(data)])
            try:
                data[k] = [float(v) for v in row]
            except ValueError as exc:
                raise ConfigError(f"{name}: non-numeric value ({exc})") from None
            k += 1
    return data[:k].copy(), header


def _moving_splines(t, p):
    """Splines of the moving stretches of samples ``p`` at times ``t``.

    Returns ``(starts, splines)``: stretch ``i`` covers the sample intervals
    from ``starts[i]``; its spline is None for a stop (the interval's two
    samples at the same position), else a cubic spline through the stretch,
    at rest (first derivative zero) where it meets a stop and not-a-knot at
    the file's ends.
    """
    step = np.hypot(*np.diff(p, axis=0).T)
    still = step <= 1e-12 * np.maximum(1.0, np.abs(p[1:]).max(axis=1))
    starts, splines = [], []
    j, n = 0, len(step)
    while j < n:
        k = j
        while k + 1 < n and still[k + 1] == still[j]:
            k += 1
        starts.append(j)
        if still[j]:
            splines.append(None)
        else:
            rest = (1, np.zeros(2))
            bc = (rest if j > 0 else "not-a-knot", rest if k + 1 < n else "not-a-knot")
            if k == j and bc == ("not-a-knot", "not-a-knot"):
                bc = "not-a-knot"  # two samples: the straight line between them
            splines.append(_spline(t[j:k + 2], p[j:k + 2], "csv", bc))
        j = k + 1
    return np.array(starts), splines


#: Trajectory kinds by their name in scenario files (the mission kinds of
#: `bsrtrack.missions` are added at the end of this module).
TRAJECTORIES = {"straight": Straight, "circle": Circle, "figure-eight": FigureEight,
                "sinusoid": Sinusoid, "waypoints": Waypoints, "csv": CsvTrajectory}


def yaw_limits(plant, thrusters):
    """Largest sustained yaw rate [rad/s] and yaw acceleration from rest [rad/s^2].

    The allocator (eq. 5-8) delivers at most ``|tau_r| = 4 c a`` with
    ``c = min(f_max - f_static, f_static - f_min)`` (0.11 N m for the paper's
    values); eq. (4) then gives ``r <= tau_r / d33`` in steady state and
    ``r' <= tau_r / m33`` from rest (0.46 rad/s and 0.0275 rad/s^2 for Table I).
    """
    tau = 4.0 * min(thrusters.f_max - thrusters.f_static,
                    thrusters.f_static - thrusters.f_min) * thrusters.a
    return tau / plant.d33, tau / plant.m33


@dataclass(frozen=True)
class TimeScaled(_Trajectory):
    """``base`` travelled ``factor`` times slower: ``p(t) = base(t / factor)``."""

    base: _Trajectory = None
    factor: float = 1.0

    def __post_init__(self):
        positive(self, "factor")

    def table(self, t):
        k = 1.0 / self.factor
        tab = self.base.table(np.asarray(t, dtype=float) * k)
        tab[:, [VXR, VYR]] *= k
        tab[:, [AXR, AYR]] *= k * k
        tab[:, RR] *= k
        return tab


def _heading_profile(traj, duration, h, current=(0.0, 0.0)):
    """Rate and acceleration of the heading the path asks for [rad/s, rad/s^2].

    In still water the path heading's (``RR``); in a constant ``current``
    (world frame [m/s]) the course through the water, of ``v_ref - current``,
    which an underactuated robot must point along (its sway is small).
    """
    # At least three samples: a one-period run (a sweep's validation) still has derivatives.
    t = np.arange(0.0, max(duration, 2 * h) + h / 2, h)
    tab = traj.table(t)
    if current[0] == 0.0 and current[1] == 0.0:
        r = tab[:, RR]
    else:
        course = np.unwrap(np.arctan2(tab[:, VYR] - current[1], tab[:, VXR] - current[0]))
        r = np.gradient(course, h)
    return r, np.gradient(r, h)


@dataclass(frozen=True)
class Violation:
    """One stretch of time where a path asks for more than a yaw limit allows.

    Attributes
    ----------
    limit : {"yaw rate", "yaw acceleration"}
    t_start, t_end, t_peak : float
        First and last sample beyond the bound, and the worst one [s].
    value : float
        The worst absolute value [rad/s or rad/s^2].
    bound : float
        ``margin`` times the limit, what the path may use.
    """

    limit: str
    t_start: float
    t_end: float
    t_peak: float
    value: float
    bound: float

    def __str__(self):
        unit = "rad/s" if self.limit == "yaw rate" else "rad/s^2"
        return (f"{self.limit} {self.value:.4g} {unit} > {self.bound:.4g} {unit} from t = "
                f"{self.t_start:.2f} to {self.t_end:.2f} s (worst at {self.t_peak:.2f} s)")


def violations(traj, duration, plant, thrusters, margin=0.8, h=0.05, current=(0.0, 0.0)):
    """Every stretch where the heading's rate or acceleration exceeds ``margin`` times
    the yaw limits (`yaw_limits`), as `Violation` s in order of time (rate first).

    The heading's rate and acceleration are sampled every ``h`` [s] over
    ``[0, duration]`` (see `check_feasible` for the parameters).
    """
    r_lim, a_lim = yaw_limits(plant, thrusters)
    r, rdot = _heading_profile(traj, duration, h, current)
    out = []
    for name, v, bound in (("yaw rate", np.abs(r), margin * r_lim),
                           ("yaw acceleration", np.abs(rdot), margin * a_lim)):
        over = v > bound
        if not over.any():
            continue
        edges = np.flatnonzero(np.diff(np.concatenate([[0], over.astype(np.int8), [0]])))
        for lo, hi in zip(edges[::2], edges[1::2], strict=True):
            k = lo + int(np.argmax(v[lo:hi]))
            out.append(Violation(name, lo * h, (hi - 1) * h, k * h, float(v[k]), bound))
    return out


def check_feasible(traj, duration, plant, thrusters, margin=0.8, h=0.05, current=(0.0, 0.0)):
    """Whether the path heading's rate and acceleration stay within the yaw limits.

    Parameters
    ----------
    traj : trajectory object
    duration : float
        Time span checked [s].
    plant, thrusters : BSRParams, ThrusterParams
        The robot (see `yaw_limits`).
    margin : float
        Fraction of each limit the path may use (the rest is left for
        feedback and disturbances).
    h : float
        Sampling step of the check [s].
    current : (float, float)
        A constant current [m/s], world frame: the heading to follow is then
        the course through the water (of the path velocity minus the
        current), which turns fast where the two nearly cancel.

    Returns
    -------
    (bool, str)
        ``(True, "")``, or ``(False, message)`` naming the limit broken, its
        worst value and when, and how many stretches of the run break a
        limit (`violations` lists them all).
    """
    r_lim, a_lim = yaw_limits(plant, thrusters)
    found = violations(traj, duration, plant, thrusters, margin, h, current)
    if not found:
        return True, ""
    who = ("the path" if current[0] == 0.0 and current[1] == 0.0 else
           f"in a ({current[0]:g}, {current[1]:g}) m/s current the course through the water")
    rate = [v for v in found if v.limit == "yaw rate"]
    if rate:
        w = max(rate, key=lambda v: v.value)
        msg = (f"{who} turns at {w.value:.3f} rad/s at t = {w.t_peak:.1f} s, above "
               f"{margin:g} x the yaw-rate limit {r_lim:.3f} rad/s (tau_r max / d33)")
    else:
        w = max(found, key=lambda v: v.value)
        msg = (f"{who}: its turn rate changes at {w.value:.4f} rad/s^2 at t = "
               f"{w.t_peak:.1f} s, above {margin:g} x the yaw-acceleration limit "
               f"{a_lim:.4f} rad/s^2 (tau_r max / m33)")
    if len(found) > 1:
        msg += f"; {len(found)} stretches break a limit, the first: {found[0]}"
    return False, msg


def feasible_or_scaled(traj, duration, plant, thrusters, margin=0.8, scale=False):
    """``traj`` if feasible; else a `TimeScaled` version (``scale=True``) or a ConfigError.

    The time-scaling factor is the smallest ``k >= 1`` with rate ``/ k`` and
    acceleration ``/ k^2`` within ``margin`` of the limits.  Returns
    ``(trajectory, message)``; the message says what was done and why.
    """
    ok, msg = check_feasible(traj, duration, plant, thrusters, margin)
    if ok:
        return traj, ""
    if not scale:
        raise ConfigError(f"infeasible trajectory: {msg}; slow it down or time-scale it")
    r_lim, a_lim = yaw_limits(plant, thrusters)
    r, rdot = _heading_profile(traj, duration, 0.05)
    k = max(1.0, np.abs(r).max() / (margin * r_lim),
            math.sqrt(np.abs(rdot).max() / (margin * a_lim)))
    k *= 1.0 + 1e-6
    return TimeScaled(traj, float(k)), f"time-scaled {k:.2f}x: {msg}"


def check_finite_reference(trajectory, duration):
    """Refuse a trajectory whose reference (position, velocity, acceleration, heading)
    overflows somewhere in ``[0, duration]`` [s] (``omega = 1e300``: finite, but its square
    is not); raises `ConfigError` with the first such time."""
    t = np.linspace(0.0, float(duration), 2001)
    with np.errstate(all="ignore"):
        table = np.asarray(trajectory.table(t), dtype=float)
    bad = ~np.isfinite(table).all(axis=1)
    if bad.any():
        raise ConfigError(f"trajectory gives a non-finite reference at t = {t[bad][0]:g} s "
                          "(a position, velocity or acceleration overflows); check its "
                          "parameters")


# The mission kinds build on this module's helpers, so they come last.
from .missions import Lawnmower, Mission, RoundedPolygon, Route, StationKeeping  # noqa: E402

TRAJECTORIES.update({"route": Route, "lawnmower": Lawnmower, "polygon": RoundedPolygon,
                     "station": StationKeeping, "mission": Mission})
