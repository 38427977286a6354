"""Missions as planners write them: line-arc routes, surveys, rounded polygons, holds.

Every kind here is a path of *pieces* of constant sharpness (the rate of
change of curvature with arc length): straight lines, circular arcs and,
after shaping, clothoids.  A piece starting at pose ``(x0, y0, th0)`` with
curvature ``k0`` and sharpness ``c`` [1/m^2] has the heading
``th(s) = th0 + k0 s + c s^2 / 2`` at arc length ``s`` and the position
``p(s) = p0 + int_0^s (cos th, sin th) ds'`` (closed form: a line, an arc,
or Fresnel integrals).  The path is travelled at ``speed`` [m/s] with a
trapezoidal profile of ``accel`` [m/s^2] from rest at the start and to rest
at the end (``s(t)``); velocity ``T s'`` and acceleration
``T s'' + N k s'^2`` (``T``, ``N`` the unit tangent and normal) follow
exactly, and the path heading is the tangent's direction, held at the end.

Kinds by their name in scenario files: ``route`` (waypoints joined by
straight legs and a circular arc of a given radius at each corner, tangent
to both legs), ``lawnmower`` (a boustrophedon survey of a rectangle),
``polygon`` (laps of a closed polygon with rounded corners),
``station`` (holds at points for dwell times, straight transits between
them) and ``mission`` (any of them, one after the other).

A curvature step (line into arc) asks for an instant change of yaw rate,
an infinite yaw acceleration: `clothoid_corners` replaces each corner by a
symmetric clothoid-arc-clothoid turn tangent to the same two legs (the
curvature then changes at a finite rate), which `bsrtrack.shaping` uses.
"""

import math
from dataclasses import dataclass, field

import numpy as np

from ._refbase import _check_points, _Trajectory, reference_table, trapezoid
from ._validate import finite, positive
from .errors import ConfigError
from .kernels.reference import PSIR, RR

__all__ = ["Route", "Lawnmower", "RoundedPolygon", "StationKeeping", "Mission",
           "piece_at", "corner_turn"]


# --- pieces of constant sharpness ---------------------------------------------

def piece_at(piece, s):
    """Position, heading and curvature at local arc lengths ``s`` of one piece.

    Parameters
    ----------
    piece : tuple
        ``(x0, y0, th0, k0, c, length)``: start position [m], heading [rad],
        curvature [1/m], sharpness [1/m^2] and length [m].
    s : ndarray
        Arc lengths from the piece's start [m], within ``[0, length]``.

    Returns
    -------
    (x, y, th, k) : ndarrays
    """
    x0, y0, th0, k0, c, _ = piece
    s = np.asarray(s, dtype=float)
    th = th0 + k0 * s + 0.5 * c * s * s
    k = k0 + c * s
    if c == 0.0 and k0 == 0.0:
        return x0 + s * math.cos(th0), y0 + s * math.sin(th0), th, k
    if c == 0.0:  # circular arc of radius 1 / |k0|
        return (x0 + (np.sin(th) - math.sin(th0)) / k0,
                y0 - (np.cos(th) - math.cos(th0)) / k0, th, k)
    # Clothoid: th = phi + sgn(c) (pi / 2) u^2 with u = a (s + k0 / c),
    # a = sqrt(|c| / pi); int cos th ds = (1 / a) int cos(phi + sgn pi u^2 / 2) du
    # in Fresnel integrals S(u) = int_0^u sin(pi w^2 / 2) dw and C(u) likewise.
    from scipy.special import fresnel
    sg = 1.0 if c > 0 else -1.0
    a = math.sqrt(abs(c) / math.pi)
    phi = th0 - k0 * k0 / (2.0 * c)
    u0 = a * k0 / c
    s_u, c_u = fresnel(a * (s + k0 / c))
    s_0, c_0 = fresnel(u0)
    dc, ds = c_u - c_0, s_u - s_0
    cp, sp = math.cos(phi), math.sin(phi)
    return x0 + (cp * dc - sg * sp * ds) / a, y0 + (sp * dc + sg * cp * ds) / a, th, k


def _chain(specs, x0, y0, th0):
    """Pieces ``(x0, y0, th0, k0, c, length)`` from ``(k0, c, length)`` specs, each
    starting where the one before ends."""
    pieces = []
    for k0, c, ell in specs:
        if ell <= 0.0:
            continue
        p = (x0, y0, th0, k0, c, ell)
        pieces.append(p)
        x, y, th, _ = piece_at(p, np.array([ell]))
        x0, y0, th0 = float(x[0]), float(y[0]), float(th[0])
    return pieces


def corner_turn(angle, radius, sharpness=None):
    """The turn of one corner as ``(k0, c, length)`` specs and its tangent length.

    Parameters
    ----------
    angle : float
        Signed turn angle [rad] (positive: to the left), ``|angle| < pi``.
    radius : float
        Radius of the planned arc [m].
    sharpness : float, optional
        None: the planned circular arc, tangent length ``R tan(|angle| / 2)``.
        Else the symmetric clothoid-arc-clothoid turn whose curvature ramps
        at ``sharpness`` [1/m^2] from 0 to ``1 / R``, holds, and ramps back
        (each clothoid turns ``1 / (2 R^2 c)``); where the two clothoids
        alone would turn more than ``|angle|``, a clothoid pair of peak
        curvature ``sqrt(|angle| c)``.

    Returns
    -------
    (specs, tangent) : list of (k0, c, length), float
        ``tangent``: distance from where the turn leaves the incoming leg to
        the corner (the legs' intersection) [m], the same on the outgoing leg
        by symmetry.
    """
    sg = 1.0 if angle > 0 else -1.0
    a = abs(angle)
    if sharpness is None:
        return [(sg / radius, 0.0, radius * a)], radius * math.tan(a / 2)
    k = 1.0 / radius
    if k * k / sharpness >= a:
        kp = math.sqrt(a * sharpness)
        ell = kp / sharpness
        specs = [(0.0, sg * sharpness, ell), (sg * kp, -sg * sharpness, ell)]
    else:
        ell = k / sharpness
        specs = [(0.0, sg * sharpness, ell), (sg * k, 0.0, radius * (a - k * k / sharpness)),
                 (sg * k, -sg * sharpness, ell)]
    end = _chain(specs, 0.0, 0.0, 0.0)
    x, y, _, _ = piece_at(end[-1], np.array([end[-1][5]]))
    # The outgoing leg passes (x, y) in direction `angle`; it meets the x axis
    # (the incoming leg) at x - y / tan(angle).
    return specs, float(x[0] - y[0] * math.cos(angle) / math.sin(angle))


def _fit_turn(angle, radius, sharpness, room):
    """A clothoid turn whose tangent length fits ``room`` [m]: of ``sharpness`` and
    ``radius`` if it fits; else the largest radius that fits at that sharpness;
    else a clothoid pair sharp enough to fit.  Returns ``(specs, tangent)``."""
    specs, tan_len = corner_turn(angle, radius, sharpness)
    if tan_len <= room:
        return specs, tan_len
    r_pair = 1.0 / math.sqrt(abs(angle) * sharpness)  # at or below it: a clothoid pair
    specs, tan_len = corner_turn(angle, r_pair, sharpness)
    if tan_len <= room:
        lo, hi = r_pair, radius
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if corner_turn(angle, mid, sharpness)[1] <= room:
                lo = mid
            else:
                hi = mid
        return corner_turn(angle, lo, sharpness)
    # A clothoid pair's size scales as 1 / sqrt(c): sharpen until it fits.
    c = sharpness * (tan_len / room) ** 2 * (1.0 + 1e-9)
    return corner_turn(angle, 1.0 / math.sqrt(abs(angle) * c), c)


def route_pieces(points, radii, sharpness=None):
    """Pieces of the line-arc path through ``points`` with a turn of ``radii[i]`` at
    interior point ``i + 1`` (see `corner_turn`; ``sharpness``: clothoid turns)."""
    pts = np.asarray(points, dtype=float)
    d = np.diff(pts, axis=0)
    lengths = np.hypot(d[:, 0], d[:, 1])
    heads = np.arctan2(d[:, 1], d[:, 0])
    angles = [float((heads[i + 1] - heads[i] + math.pi) % (2 * math.pi) - math.pi)
              for i in range(len(heads) - 1)]
    planned = [corner_turn(a, r)[1] if a != 0.0 else 0.0
               for a, r in zip(angles, radii, strict=True)]
    turns = []
    for i, (a, r) in enumerate(zip(angles, radii, strict=True)):
        if a == 0.0:
            turns.append(([], 0.0))
        elif sharpness is None:
            turns.append(corner_turn(a, r))
        else:
            # Each leg is shared by the turns at its ends in proportion to their
            # planned tangent lengths; a leg ending the route is the turn's alone.
            def share(leg, mine, other):
                return lengths[leg] * (mine / (mine + other) if mine + other > 0 else 0.5)
            before = share(i, planned[i], planned[i - 1] if i > 0 else 0.0)
            after = share(i + 1, planned[i], planned[i + 1] if i + 1 < len(planned) else 0.0)
            turns.append(_fit_turn(a, r, sharpness, min(before, after)))
    specs = []
    for i in range(len(lengths)):
        start = turns[i - 1][1] if i > 0 else 0.0
        end = turns[i][1] if i < len(turns) else 0.0
        specs.append((0.0, 0.0, lengths[i] - start - end))
        if i < len(turns):
            specs.extend(turns[i][0])
    return _chain(specs, float(pts[0, 0]), float(pts[0, 1]), float(heads[0]))


class _PiecewisePath(_Trajectory):
    """Shared machinery: pieces, the speed profile and the reference rows.

    Subclasses set ``_pieces`` (a tuple of pieces) in ``__post_init__`` and
    have ``speed`` and ``accel`` fields.
    """

    def _setup(self, pieces):
        if not pieces:
            raise ConfigError(f"{type(self).__name__}: the path has no length")
        starts = np.concatenate([[0.0], np.cumsum([p[5] for p in pieces])])
        object.__setattr__(self, "_pieces", tuple(pieces))
        object.__setattr__(self, "_starts", starts)

    @property
    def length(self):
        """Path length [m]."""
        return float(self._starts[-1])

    @property
    def end_time(self):
        """When the reference comes to rest at the end [s]."""
        return trapezoid(np.array([0.0]), self.length, self.speed, self.accel)[3]

    def geometry(self, s):
        """``(x, y, th, k)`` at arc lengths ``s`` [m] (clipped to the path)."""
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        idx = np.clip(np.searchsorted(self._starts, s, side="right") - 1, 0,
                      len(self._pieces) - 1)
        out = [np.empty_like(s) for _ in range(4)]
        for j in np.unique(idx):
            m = idx == j
            for o, v in zip(out, piece_at(self._pieces[j], s[m] - self._starts[j]), strict=True):
                o[m] = v
        return tuple(out)

    def table(self, t):
        s, ds, dds, _ = trapezoid(np.asarray(t, dtype=float), self.length, self.speed,
                                  self.accel)
        x, y, th, k = self.geometry(s)
        c, sn = np.cos(th), np.sin(th)
        tab = reference_table(x, y, c * ds, sn * ds, c * dds - sn * k * ds * ds,
                              sn * dds + c * k * ds * ds)
        tab[:, PSIR] = (th + math.pi) % (2 * math.pi) - math.pi  # exact, also at rest
        tab[:, RR] = k * ds
        return tab

    def clothoid_corners(self, sharpness):
        """This path with clothoid turns (`corner_turn`) of sharpness
        ``sharpness(speed)`` [1/m^2]."""
        raise NotImplementedError


def _as_points(value, what, least=2):
    try:
        pts = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        pts = np.zeros(0)
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < least or not np.isfinite(pts).all():
        raise ConfigError(f"{what} must be at least {least} [x, y] pairs, got {value!r}")
    _check_points(pts, what)
    return pts


def _radii(radius, n, what):
    """One radius per corner from a number or a list of ``n``."""
    r = np.atleast_1d(np.asarray(radius, dtype=float))
    if r.size == 1:
        r = np.full(n, float(r[0]))
    if r.size != n or not np.isfinite(r).all() or (r <= 0).any():
        raise ConfigError(f"{what} must be a radius > 0 [m] or one per corner ({n}), "
                          f"got {radius!r}")
    return r


@dataclass(frozen=True)
class Route(_PiecewisePath):
    """The waypoints ``points`` [[x, y], ...] [m] joined by straight legs and, at each
    corner, a circular arc of ``radius`` [m] (one number, or one per corner) tangent
    to both legs, travelled at ``speed`` [m/s] (trapezoidal profile of ``accel``
    [m/s^2]).

    The arc at corner ``i`` leaves the incoming leg ``R tan(a / 2)`` before
    the waypoint (``a`` the turn angle) and has length ``R a``; the route
    does not pass through its corner waypoints, it cuts them by
    ``R (1 / cos(a / 2) - 1)``.  The arcs of a leg's two ends must fit on it.
    """

    points: tuple = ((0.0, 0.0), (4.0, 0.0), (4.0, 3.0), (0.0, 3.0))
    radius: tuple = (0.5,)
    speed: float = 0.1
    accel: float = 0.01
    _sharpness: float = field(default=None, repr=False)
    _pieces: tuple = field(default=None, init=False, repr=False, compare=False)
    _starts: np.ndarray = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self):
        pts = _as_points(self.points, f"{type(self).__name__}.points")
        seg = np.hypot(*np.diff(pts, axis=0).T)
        if np.any(seg <= 0):
            raise ConfigError(f"{type(self).__name__}.points: consecutive waypoints must differ")
        object.__setattr__(self, "points", tuple(map(tuple, pts.tolist())))
        if not isinstance(self.radius, tuple):
            object.__setattr__(self, "radius", (self.radius,))
        finite(self, "radius")
        positive(self, "speed", "accel")
        radii = _radii(self.radius, len(pts) - 2, f"{type(self).__name__}.radius")
        d = np.diff(pts, axis=0)
        heads = np.arctan2(d[:, 1], d[:, 0])
        turn = np.abs((np.diff(heads) + math.pi) % (2 * math.pi) - math.pi)
        if np.any(turn > math.pi - 1e-6):
            i = int(np.argmax(turn > math.pi - 1e-6)) + 1
            raise ConfigError(f"{type(self).__name__}.points: the route turns back on itself "
                              f"at point {i}; a turn of 180 degrees needs two corners")
        tan_len = radii * np.tan(turn / 2)
        room = seg - np.concatenate([[0.0], tan_len]) - np.concatenate([tan_len, [0.0]])
        if np.any(room < -1e-9):
            i = int(np.argmin(room))
            raise ConfigError(f"{type(self).__name__}.radius: the turns at the ends of leg {i} "
                              f"({seg[i]:.4g} m) need {seg[i] - room[i]:.4g} m; use smaller radii")
        self._setup(route_pieces(pts, radii, self._sharpness))

    def clothoid_corners(self, sharpness):
        return Route(self.points, self.radius, self.speed, self.accel,
                     float(sharpness(self.speed)))


def _closed_route(vertices, radius, laps):
    """Waypoints (and radii) of ``laps`` laps of a closed polygon, from the middle of
    its first side back to it."""
    v = np.asarray(vertices, dtype=float)
    n = len(v)
    start = 0.5 * (v[0] + v[1])
    pts = [start] + [v[(i + 1) % n] for i in range(n * laps)] + [start]
    r = np.resize(radius, n)
    radii = [r[(i + 1) % n] for i in range(n * laps)]
    return np.array(pts), radii


@dataclass(frozen=True)
class RoundedPolygon(_PiecewisePath):
    """``laps`` laps of the closed polygon ``vertices`` [[x, y], ...] [m] with each
    corner rounded by a circular arc of ``radius`` [m] (one, or one per vertex),
    from the middle of the first side back to it, at ``speed`` [m/s] (trapezoidal
    profile of ``accel`` [m/s^2])."""

    vertices: tuple = ((0.0, 0.0), (3.0, 0.0), (3.0, 3.0), (0.0, 3.0))
    radius: tuple = (0.5,)
    laps: int = 1
    speed: float = 0.1
    accel: float = 0.01
    _sharpness: float = field(default=None, repr=False)
    _pieces: tuple = field(default=None, init=False, repr=False, compare=False)
    _starts: np.ndarray = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self):
        v = _as_points(self.vertices, f"{type(self).__name__}.vertices", least=3)
        object.__setattr__(self, "vertices", tuple(map(tuple, v.tolist())))
        if not isinstance(self.radius, tuple):
            object.__setattr__(self, "radius", (self.radius,))
        if not (isinstance(self.laps, int) and not isinstance(self.laps, bool)
                and 1 <= self.laps <= 1000):
            raise ConfigError(f"{type(self).__name__}.laps must be an integer from 1 to 1000, got "
                              f"{self.laps!r}")
        radii = _radii(self.radius, len(v), f"{type(self).__name__}.radius")
        pts, r = _closed_route(v, radii, self.laps)
        object.__setattr__(self, "_route", Route(tuple(map(tuple, pts.tolist())), tuple(r),
                                                 self.speed, self.accel, self._sharpness))
        self._setup(self._route._pieces)

    def clothoid_corners(self, sharpness):
        return RoundedPolygon(self.vertices, self.radius, self.laps, self.speed, self.accel,
                              float(sharpness(self.speed)))


@dataclass(frozen=True)
class Lawnmower(_PiecewisePath):
    """A boustrophedon survey: ``width`` [m] legs along ``heading`` [rad] from
    ``origin`` [m], ``spacing`` [m] apart to the left, over a strip ``height``
    [m] deep (``floor(height / spacing) + 1`` legs), joined by U-turns of two
    quarter arcs of ``turn_radius`` [m] (at most ``spacing / 2``; equal to it:
    semicircles), at ``speed`` [m/s] (trapezoidal profile of ``accel`` [m/s^2])."""

    origin: tuple = (0.0, 0.0)
    width: float = 4.0
    height: float = 3.0
    spacing: float = 1.0
    turn_radius: float = 0.5
    heading: float = 0.0
    speed: float = 0.1
    accel: float = 0.01
    _sharpness: float = field(default=None, repr=False)
    _pieces: tuple = field(default=None, init=False, repr=False, compare=False)
    _starts: np.ndarray = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self):
        finite(self, "origin", "heading")
        positive(self, "width", "height", "spacing", "turn_radius", "speed", "accel")
        if len(self.origin) != 2:
            raise ConfigError(f"{type(self).__name__}.origin must be [x, y], got {self.origin!r}")
        if self.turn_radius > self.spacing / 2 * (1 + 1e-12):
            raise ConfigError(f"{type(self).__name__}.turn_radius must be at most spacing / 2 = "
                              f"{self.spacing / 2:g} m, got {self.turn_radius!r}")
        if self.width <= 2 * self.turn_radius:
            raise ConfigError(f"{type(self).__name__}.width must exceed 2 x turn_radius = "
                              f"{2 * self.turn_radius:g} m, got {self.width!r}")
        legs = int(math.floor(self.height / self.spacing + 1e-9)) + 1
        if legs < 2 or legs > 10_000:
            raise ConfigError(f"{type(self).__name__}.height / spacing must give 2 to 10,000 "
                              f"legs, got {legs}")
        local = []
        for i in range(legs):
            y = i * self.spacing
            ends = [(0.0, y), (self.width, y)]
            local.extend(ends if i % 2 == 0 else ends[::-1])
        c, s = math.cos(self.heading), math.sin(self.heading)
        pts = np.array([(self.origin[0] + c * x - s * y, self.origin[1] + s * x + c * y)
                        for x, y in local])
        _check_points(pts, "trajectory (lawnmower)")
        # Semicircles (turn_radius = spacing / 2): the leg between a U-turn's two
        # quarter arcs has no length, and `_chain` leaves it out.
        self._setup(route_pieces(pts, [self.turn_radius] * (len(pts) - 2), self._sharpness))

    def clothoid_corners(self, sharpness):
        return Lawnmower(self.origin, self.width, self.height, self.spacing, self.turn_radius,
                         self.heading, self.speed, self.accel, float(sharpness(self.speed)))


@dataclass(frozen=True)
class StationKeeping(_Trajectory):
    """Hold each of ``points`` [[x, y], ...] [m] for its ``dwell`` [s] (one number or
    one per point), with straight transits between them at ``speed`` [m/s]
    (from rest to rest, trapezoidal profile of ``accel``).  While holding, the
    path heading is the last transit's direction (the first hold: the first
    transit's, or ``heading`` [rad] when there is one point); at the start of a
    transit it switches to the new direction (a turn in place)."""

    points: tuple = ((0.0, 0.0),)
    dwell: tuple = (60.0,)
    speed: float = 0.1
    accel: float = 0.01
    heading: float = 0.0
    _parts: tuple = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self):
        pts = _as_points(self.points, f"{type(self).__name__}.points", least=1)
        object.__setattr__(self, "points", tuple(map(tuple, pts.tolist())))
        if not isinstance(self.dwell, tuple):
            object.__setattr__(self, "dwell", (self.dwell,))
        finite(self, "dwell", "heading")
        positive(self, "speed", "accel")
        dw = np.resize(np.asarray(self.dwell, dtype=float), len(pts))
        if len(self.dwell) not in (1, len(pts)) or (dw < 0).any():
            raise ConfigError(f"{type(self).__name__}.dwell must be one time >= 0 [s] or one "
                              f"per point ({len(pts)}), got {self.dwell!r}")
        parts, head = [], self.heading
        d = np.diff(pts, axis=0)
        if len(d):
            head = math.atan2(d[0, 1], d[0, 0])
        for i, p in enumerate(pts):
            parts.append(_Hold(tuple(p), head, float(dw[i])))
            if i + 1 < len(pts):
                if np.allclose(pts[i + 1], p, rtol=0, atol=1e-12):
                    raise ConfigError(f"{type(self).__name__}.points: consecutive points "
                                      "must differ")
                head = math.atan2(*(pts[i + 1] - p)[::-1])
                parts.append(Route((tuple(p), tuple(pts[i + 1])), (0.5,), self.speed,
                                   self.accel))
        object.__setattr__(self, "_parts", tuple(parts))

    @property
    def end_time(self):
        return float(sum(p.end_time for p in self._parts))

    def table(self, t):
        return _sequence_table(self._parts, t)


@dataclass(frozen=True)
class _Hold(_Trajectory):
    """Rest at ``point`` with path heading ``heading`` for ``dwell`` [s]."""

    point: tuple
    heading: float
    dwell: float

    @property
    def end_time(self):
        return self.dwell

    def table(self, t):
        t = np.asarray(t, dtype=float)
        z = np.zeros_like(t)
        tab = reference_table(z + self.point[0], z + self.point[1], z, z, z, z)
        tab[:, PSIR] = self.heading
        return tab


def _sequence_table(parts, t):
    """Rows of ``parts`` run one after another (each for its ``end_time``), the last
    one's rows after the end."""
    t = np.asarray(t, dtype=float)
    starts = np.concatenate([[0.0], np.cumsum([p.end_time for p in parts])])
    idx = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(parts) - 1)
    out = np.empty((len(t), parts[0].table(np.zeros(1)).shape[1]))
    for j in np.unique(idx):
        m = idx == j
        out[m] = parts[j].table(t[m] - starts[j])
    return out


#: Kinds a mission may join.
MISSION_PARTS = {"route": Route, "lawnmower": Lawnmower, "polygon": RoundedPolygon,
                 "station": StationKeeping}


def _endpoint(part, end):
    tab = part.table(np.array([part.end_time if end else 0.0]))[0]
    return np.array(tab[:2]), float(tab[PSIR])


@dataclass(frozen=True)
class Mission(_Trajectory):
    """``parts`` (routes, lawnmowers, polygons, station keeping) flown one after
    another, each from rest to rest.  Where a part does not start where the one
    before ended, a straight transit at the next part's speed joins them."""

    parts: tuple = ()
    _legs: tuple = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self):
        if not isinstance(self.parts, tuple) or not self.parts:
            raise ConfigError(f"{type(self).__name__}.parts must be at least one part "
                              "([[trajectory.parts]] with kind = 'route', 'lawnmower', "
                              "'polygon' or 'station')")
        legs = []
        for i, part in enumerate(self.parts):
            if not isinstance(part, tuple(MISSION_PARTS.values())):
                raise ConfigError(f"{type(self).__name__}.parts[{i}] must be one of "
                                  f"{', '.join(MISSION_PARTS)}, got {type(part).__name__}")
            if legs:
                (p0, _), (p1, _) = _endpoint(legs[-1], True), _endpoint(part, False)
                if np.hypot(*(p1 - p0)) > 1e-9:
                    legs.append(Route((tuple(p0), tuple(p1)), (0.5,), part.speed, part.accel))
            legs.append(part)
        object.__setattr__(self, "_legs", tuple(legs))

    @property
    def end_time(self):
        return float(sum(p.end_time for p in self._legs))

    def table(self, t):
        return _sequence_table(self._legs, t)

    def clothoid_corners(self, sharpness):
        """Each part's corners as clothoids (``sharpness``: a function of its speed)."""
        return Mission(tuple(p.clothoid_corners(sharpness)
                             if hasattr(p, "clothoid_corners") else p for p in self.parts))
