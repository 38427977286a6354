"""Pose and force logs for identification: CSV files and ``serve``/``sitl`` MCAP logs.

A log is a uniformly sampled record of what the camera saw and what the
propellers were told: times ``t`` [s], poses ``(x, y, psi)`` [m, m, rad]
and the four propeller forces ``(f1, f2, f3, f4)`` [N] applied from
``t[k]`` to ``t[k+1]`` (zero-order hold, as the simulator and the SITL
apply them).

Sources
-------
CSV
    A header ``t,x,y,psi,f1,f2,f3,f4`` and one row per control period.  A
    ``trace.csv`` of ``bsrtrack run --csv`` is read too: its ``x, y, psi`` are
    the true state, so its ``x_meas, y_meas, psi_meas`` (what the camera
    delivered) are taken instead.
``bsrtrack serve`` MCAP
    ``/bsrtrack/period`` messages that answer a pose: the pose stamp
    (``stamp_us``), the pose received and the forces sent in reply.
``bsrtrack sitl`` MCAP
    ``/sitl/period``: the period time, the pose the camera sent and the
    forces the plant was driven with over the period.

Only the thrust geometry and bounds (``[thrusters]``) are taken from a
log's recorded scenario: its ``[plant]`` is what is to be identified and is
never read.

Every check that fails raises `LogError` with one line naming the log, what
is wrong and where (`check_log`).
"""

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import BsrtrackError

__all__ = ["Log", "LogError", "read_log_file", "check_log", "CSV_COLUMNS"]

CSV_COLUMNS = ("t", "x", "y", "psi", "f1", "f2", "f3", "f4")
#: A step longer than this many sample periods is a gap.
GAP_FACTOR = 1.5
#: Forces may exceed the bounds by this much [N] (float32 on the MAVLink link).
FORCE_TOL = 1e-5


class LogError(BsrtrackError):
    """A log that cannot be identified from (one line: what is missing and where)."""


@dataclass(frozen=True)
class Log:
    """One uniformly sampled pose and force record.

    Attributes
    ----------
    name : str
        Where it came from (a path), for messages.
    t : ndarray, shape (n,)
        Sample times [s].
    pose : ndarray, shape (n, 3)
        Measured ``(x, y, psi)`` [m, m, rad] (psi as logged, any wrapping).
    forces : ndarray, shape (n, 4)
        Propeller forces [N] held from ``t[k]`` to ``t[k+1]``.
    kind : {"csv", "serve", "sitl"}
    scenario : dict or None
        The scenario recorded in an MCAP log (only its ``thrusters`` are used).
    """

    name: str
    t: np.ndarray
    pose: np.ndarray
    forces: np.ndarray
    kind: str = "csv"
    scenario: dict = field(default=None, repr=False)

    @property
    def period(self):
        """Median sample period [s]."""
        return float(np.median(np.diff(self.t))) if len(self.t) > 1 else math.nan

    @property
    def duration(self):
        """``t[-1] - t[0]`` plus one period [s] (the last forces are held one period)."""
        return float(self.t[-1] - self.t[0]) + self.period if len(self.t) > 1 else 0.0


def _read_csv(path):
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except UnicodeDecodeError as exc:
        raise LogError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    header = [h.strip().lower() for h in rows[0]] if rows else []
    missing = [c for c in CSV_COLUMNS if c not in header]
    if missing:
        raise LogError(f"{path}: missing column{'s' if len(missing) > 1 else ''} "
                       f"{', '.join(missing)}; a log needs the header {','.join(CSV_COLUMNS)}")
    # A simulation's trace: the camera's pose, not the true one.
    names = [f"{c}_meas" if f"{c}_meas" in header and c in ("x", "y", "psi") else c
             for c in CSV_COLUMNS]
    cols = [header.index(c) for c in names]
    data = np.empty((len(rows) - 1, len(CSV_COLUMNS)))
    n = 0
    for line, row in enumerate(rows[1:], 2):
        if not row:
            continue
        if len(row) != len(header):
            raise LogError(f"{path}: line {line} has {len(row)} values, the header {len(header)}")
        try:
            data[n] = [float(row[c]) for c in cols]
        except ValueError:
            bad = next(CSV_COLUMNS[i] for i, c in enumerate(cols) if not _is_float(row[c]))
            raise LogError(f"{path}: line {line}: {bad} = {row[cols[CSV_COLUMNS.index(bad)]]!r}"
                           " is not a number") from None
        n += 1
    data = data[:n]
    return Log(str(path), data[:, 0], data[:, 1:4], data[:, 4:8], "csv")


def _is_float(text):
    try:
        float(text)
    except ValueError:
        return False
    return True


def _vec(msg, key, n, path, where):
    v = msg.get(key)
    if not isinstance(v, list) or len(v) < n:
        raise LogError(f"{path}: {where} has no {key} of {n} numbers")
    return [float(x) if x is not None else math.nan for x in v[:n]]


def _read_mcap(path):
    from ..deploy.mcaplog import read_log
    topics = read_log(path)
    if topics.get("/sitl/period"):
        rows = topics["/sitl/period"]
        meta = (topics.get("/sitl/meta") or [{}])[0]
        t = [float(r["t"]) for r in rows]
        pose = [_vec(r, "pose", 3, path, f"/sitl/period k={r.get('k')}") for r in rows]
        forces = [_vec(r, "forces", 4, path, f"/sitl/period k={r.get('k')}") for r in rows]
        kind = "sitl"
    elif "/bsrtrack/meta" in topics:
        rows = [p for p in topics.get("/bsrtrack/period", []) if p.get("pose")]
        meta = topics["/bsrtrack/meta"][0]
        t = [r["stamp_us"] * 1e-6 for r in rows]
        pose = [_vec(r, "pose", 3, path, f"/bsrtrack/period seq={r.get('seq')}") for r in rows]
        forces = [_vec(r, "forces", 4, path, f"/bsrtrack/period seq={r.get('seq')}")
                  for r in rows]
        kind = "serve"
    else:
        raise LogError(f"{path}: neither a serve log (/bsrtrack/period) nor a sitl log "
                       "(/sitl/period)")
    if not rows:
        raise LogError(f"{path}: the log has no periods with a pose")
    return Log(str(path), np.asarray(t, float), np.asarray(pose, float).reshape(-1, 3),
               np.asarray(forces, float).reshape(-1, 4), kind, meta.get("scenario"))


def read_log_file(path):
    """Read a CSV or MCAP log (by suffix) into a `Log`, unchecked (see `check_log`).

    Raises
    ------
    LogError
        The file is missing, of an unknown kind or malformed.
    """
    path = Path(path)
    if not path.is_file():
        raise LogError(f"log {path} does not exist")
    if path.suffix == ".csv":
        return _read_csv(path)
    if path.suffix == ".mcap":
        return _read_mcap(path)
    raise LogError(f"log {path}: expected a .csv (columns {','.join(CSV_COLUMNS)}) or a "
                   "serve/sitl .mcap log")


def check_log(log, thrusters, min_duration):
    """Refuse a log that cannot be identified from, naming the first problem.

    Checks, in order: at least two samples; every value finite (NaN or
    infinite values name their row, time and column); stamps strictly
    increasing; no gap (a step longer than ``GAP_FACTOR`` periods); long
    enough (``min_duration`` [s]); every force within ``[f_min, f_max]``
    of ``thrusters`` (to ``FORCE_TOL``).

    Parameters
    ----------
    log : Log
    thrusters : ThrusterParams
    min_duration : float
        Shortest usable log [s].

    Raises
    ------
    LogError
    """
    name = log.name
    n = len(log.t)
    if n < 2:
        raise LogError(f"{name}: too short: {n} sample{'s' if n != 1 else ''}; identification "
                       f"needs at least {min_duration:g} s")
    data = np.column_stack([log.t, log.pose, log.forces])
    bad = ~np.isfinite(data)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        what = "NaN" if math.isnan(data[row, col]) else "infinite"
        tt = f"t = {log.t[row]:.3f} s" if math.isfinite(log.t[row]) else "no time"
        raise LogError(f"{name}: {CSV_COLUMNS[col]} is {what} at sample {row} ({tt}); "
                       "drop or repair those rows (a log must be finite throughout)")
    dt = np.diff(log.t)
    back = np.flatnonzero(dt <= 0)
    if back.size:
        i = int(back[0])
        verb = "repeats" if dt[i] == 0 else "goes backwards"
        raise LogError(f"{name}: time stamp {verb} at sample {i + 1} ({log.t[i + 1]:.6f} s after "
                       f"{log.t[i]:.6f} s); stamps must increase strictly")
    h = float(np.median(dt))
    gaps = np.flatnonzero(dt > GAP_FACTOR * h)
    if gaps.size:
        i = int(gaps[0])
        raise LogError(f"{name}: gap of {dt[i]:.3f} s at t = {log.t[i]:.3f} s (about "
                       f"{round(dt[i] / h) - 1} samples missing; the log is sampled every "
                       f"{h:.4g} s): split the log there or fill it")
    if log.duration < min_duration:
        raise LogError(f"{name}: too short: {log.duration:.1f} s; identification needs at least "
                       f"{min_duration:g} s")
    lo, hi = thrusters.f_min - FORCE_TOL, thrusters.f_max + FORCE_TOL
    out = (log.forces < lo) | (log.forces > hi)
    if out.any():
        row, col = np.argwhere(out)[0]
        raise LogError(f"{name}: f{col + 1} = {log.forces[row, col]:.6g} N at t = "
                       f"{log.t[row]:.3f} s is outside the thrust limits [{thrusters.f_min:g}, "
                       f"{thrusters.f_max:g}] N (give the robot's [thrusters] with --scenario)")
    return h
