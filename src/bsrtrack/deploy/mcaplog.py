"""MCAP logs with JSON messages and JSON Schemas (Foxglove opens them as they are).

A log of ``bsrtrack serve`` has these topics (schemas in `SCHEMAS`, one
message per line of the tables in docs/deploy.md):

``/bsrtrack/meta`` (``bsrtrack.Meta``), once
    the scenario as a dict, the failsafe configuration, the serve options,
    the time scale and the bsrtrack version.
``/bsrtrack/input`` (``bsrtrack.Input``), every event fed to the supervisor
    ``seq``, ``kind`` (``pose``, ``tick``, ``heartbeat``, ``start``,
    ``sent``), ``t`` [s, the serve clock], and for a pose ``stamp_us`` and
    ``pose`` ``[x, y, psi]`` as received (float32 widened to float64), for
    ``sent`` ``t_recv`` and ``t_sent``.  ``bsrtrack replay`` re-runs these.
``/bsrtrack/period`` (``bsrtrack.Period``), every reply sent
    ``seq`` of the event it answers, ``stamp_us``, ``t_recv``, ``t_sent``
    [s], ``compute`` (``t_sent - t_recv``) [s], ``age`` (``t_recv`` minus
    the pose stamp: the latency when both ends share a clock) [s],
    ``late`` (later than the deadline), ``mode``, ``failsafe`` (active
    causes), ``tracking``, ``t_ref`` [s], ``reference`` (row ``xr, yr, vxr,
    vyr, axr, ayr, psi_r, r_r``), ``pose``, ``forces`` [N] (float64, before
    the float32 of MAVLink), ``controls`` (``forces / f_max``) and
    ``internals`` (demanded and applied wrench, allocator scale, yaw
    reference, TD and ESO states).
``/bsrtrack/event`` (``bsrtrack.Event``), every failsafe entry and exit
    ``t``, ``cause``, ``action``, ``since`` (when the condition began),
    ``detail``, ``text`` (the STATUSTEXT sent).
``/bsrtrack/link`` (``bsrtrack.Link``), at most once a second
    ``t``, ``dropped`` (packets refused since the last one, by reason),
    ``senders`` (the last sender of each), ``total`` (since the start).

The SITL's log (``bsrtrack sitl --log``) has ``/sitl/meta`` and
``/sitl/period`` (``bsrtrack.SitlPeriod``: true state, pose sent or why not,
forces applied, their stamp, whether the reply came in time, ``e_d``,
``e_theta``).

Non-finite numbers, which JSON lacks, are written as the strings ``"NaN"``,
``"Infinity"`` and ``"-Infinity"``.  Floats are written with Python's
shortest round-tripping repr, so a log reproduces every float64 exactly.
Every message is written to the file as it comes, without chunks or
compression, and flushed to the operating system: a ``serve`` killed with
``kill -9`` leaves a log without its closing summary that `read_log` (and
so ``log-report`` and ``replay``) reads up to the last message written.
Log times are the monotonic clock, anchored once to the wall clock when the
log is opened (a wall clock stepped by NTP moves no message).
"""

import json
import math
import os
import time
from pathlib import Path

from ..errors import BsrtrackError

__all__ = ["LogWriter", "read_log", "SCHEMAS", "encode_floats", "decode_floats"]

_NUM = {"type": ["number", "string"]}
_VEC = {"type": "array", "items": _NUM}
_OBJ = {"type": "object"}


def _schema(title, props, required=None):
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title,
            "type": "object", "properties": props, "required": list(required or props)}


#: JSON Schema of each message type, by schema name.
SCHEMAS = {
    "bsrtrack.Meta": _schema("bsrtrack.Meta", {
        "kind": {"type": "string"}, "version": {"type": "string"},
        "scenario": _OBJ, "config": _OBJ, "options": _OBJ}),
    "bsrtrack.Input": _schema("bsrtrack.Input", {
        "seq": {"type": "integer"}, "kind": {"enum": ["pose", "tick", "heartbeat", "start",
                                                      "sent"]},
        "t": _NUM, "stamp_us": {"type": "integer"}, "pose": _VEC,
        "t_recv": _NUM, "t_sent": _NUM}, ["seq", "kind", "t"]),
    "bsrtrack.Period": _schema("bsrtrack.Period", {
        "seq": {"type": "integer"}, "stamp_us": {"type": "integer"}, "t_recv": _NUM,
        "t_sent": _NUM, "compute": _NUM, "age": _NUM, "late": {"type": "boolean"},
        "mode": {"type": "string"}, "failsafe": {"type": "array", "items": {"type": "string"}},
        "tracking": {"type": "boolean"}, "t_ref": _NUM, "reference": _VEC, "pose": _VEC,
        "forces": _VEC, "controls": _VEC, "internals": {"type": ["object", "null"]}},
        ["seq", "stamp_us", "t_recv", "t_sent", "mode", "tracking", "forces", "controls"]),
    "bsrtrack.Event": _schema("bsrtrack.Event", {
        "t": _NUM, "cause": {"type": "string"}, "action": {"enum": ["enter", "exit"]},
        "since": _NUM, "detail": {"type": "string"}, "text": {"type": "string"}}),
    "bsrtrack.SitlPeriod": _schema("bsrtrack.SitlPeriod", {
        "k": {"type": "integer"}, "t": _NUM, "stamp_us": {"type": "integer"},
        "state": _VEC, "pose": _VEC, "sent": {"type": "string"}, "forces": _VEC,
        "forces_stamp_us": {"type": "integer"}, "on_time": {"type": "boolean"},
        "t_ref": _NUM, "e_d": _NUM, "e_theta": _NUM}),
    "bsrtrack.Link": _schema("bsrtrack.Link", {
        "t": _NUM, "dropped": _OBJ, "senders": _OBJ, "total": _OBJ}),
}

TOPICS = {"/bsrtrack/meta": "bsrtrack.Meta", "/bsrtrack/input": "bsrtrack.Input",
          "/bsrtrack/period": "bsrtrack.Period", "/bsrtrack/event": "bsrtrack.Event",
          "/bsrtrack/link": "bsrtrack.Link",
          "/sitl/meta": "bsrtrack.Meta", "/sitl/period": "bsrtrack.SitlPeriod"}

_NONFINITE = {"NaN": math.nan, "Infinity": math.inf, "-Infinity": -math.inf}


def encode_floats(obj):
    """``obj`` with non-finite floats as strings (JSON has none) and arrays as lists."""
    if isinstance(obj, float):
        if math.isfinite(obj):
            return obj
        return "NaN" if math.isnan(obj) else ("Infinity" if obj > 0 else "-Infinity")
    if isinstance(obj, dict):
        return {k: encode_floats(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [encode_floats(v) for v in obj]
    if hasattr(obj, "tolist"):
        return encode_floats(obj.tolist())
    return obj


def decode_floats(obj):
    """Inverse of `encode_floats`."""
    if isinstance(obj, str) and obj in _NONFINITE:
        return _NONFINITE[obj]
    if isinstance(obj, dict):
        return {k: decode_floats(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [decode_floats(v) for v in obj]
    return obj


def _import_mcap():
    try:
        import mcap.reader
        import mcap.writer
    except ImportError:
        raise BsrtrackError('MCAP logs need the mcap package: pip install "bsrtrack[deploy]"'
                            ) from None
    return mcap


class LogWriter:
    """An MCAP file of JSON messages, readable at every moment it is written.

    Parameters
    ----------
    path : str or Path
    topics : iterable of str
        Topics of `TOPICS` to register.
    overwrite : bool
        Replace an existing file (refused otherwise).
    """

    def __init__(self, path, topics, overwrite=False):
        mcap = _import_mcap()
        from .._version import __version__
        self.path = Path(path)
        if self.path.suffix != ".mcap":
            raise BsrtrackError(f"log {self.path} must end in .mcap")
        if self.path.is_dir():
            raise BsrtrackError(f"log {self.path} is a folder; give a FILE.mcap")
        if self.path.exists() and not overwrite:
            raise BsrtrackError(f"log {self.path} exists; pass --overwrite or choose another "
                                "--log")
        flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if overwrite else os.O_EXCL)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path, flags, 0o644)
        except FileExistsError:
            raise BsrtrackError(f"log {self.path} exists; pass --overwrite or choose another "
                                "--log") from None
        except OSError as exc:
            raise BsrtrackError(f"cannot write log {self.path}: {exc.strerror}") from None
        self._fh = os.fdopen(fd, "wb")
        # The anchor: log times are monotonic, shown as wall-clock times.
        self.wall_start_ns = time.time_ns()
        self._mono_start_ns = time.monotonic_ns()
        # No chunks: each message reaches the file when written (a chunk would hold the
        # last second or so in memory until it is full).
        self._w = mcap.writer.Writer(self._fh, use_chunking=False)
        self._w.start(profile="", library=f"bsrtrack {__version__}")
        self._channels = {}
        schema_ids = {}
        for topic in topics:
            name = TOPICS[topic]
            if name not in schema_ids:
                schema_ids[name] = self._w.register_schema(
                    name=name, encoding="jsonschema",
                    data=json.dumps(SCHEMAS[name]).encode())
            self._channels[topic] = self._w.register_channel(
                topic=topic, message_encoding="json", schema_id=schema_ids[name])
        self._fh.flush()
        self._seq = 0
        self.closed = False

    def write(self, topic, message):
        """Append ``message`` (a dict) on ``topic`` and hand it to the operating system."""
        data = json.dumps(encode_floats(message), separators=(",", ":"), allow_nan=False)
        now = self.wall_start_ns + time.monotonic_ns() - self._mono_start_ns
        self._seq += 1
        self._w.add_message(self._channels[topic], log_time=now, data=data.encode(),
                            publish_time=now, sequence=self._seq)
        self._fh.flush()

    def close(self):
        """Write the summary and close the file."""
        if self.closed:
            return
        self.closed = True
        self._w.finish()
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self._fh.close()

    def abort(self):
        """Close the file as it is (readable, without its summary)."""
        if not self.closed:
            self.closed = True
            self._fh.close()


def read_log(path):
    """Messages of an MCAP log by topic, in the order written (``mcap``'s reader).

    Returns a dict ``topic -> list of dicts`` (non-finite values decoded).
    """
    mcap = _import_mcap()
    path = Path(path)
    if not path.is_file():
        raise BsrtrackError(f"log {path} does not exist")
    out = {}
    try:
        with open(path, "rb") as fh:
            reader = mcap.reader.make_reader(fh)
            for _schema, channel, message in reader.iter_messages(log_time_order=False):
                out.setdefault(channel.topic, []).append(
                    decode_floats(json.loads(message.data)))
        return out
    except Exception as exc:  # the mcap library raises its own types for damaged files
        if isinstance(exc, BsrtrackError):
            raise
        first = exc
    # No summary at the end (the writer was killed): read the records in order up to the
    # last whole one.
    out = {}
    try:
        with open(path, "rb") as fh:
            reader = mcap.reader.NonSeekingReader(fh)
            for _schema, channel, message in reader.iter_messages(log_time_order=False):
                out.setdefault(channel.topic, []).append(
                    decode_floats(json.loads(message.data)))
    except Exception:  # noqa: BLE001 - the truncated tail
        pass
    if not out:
        raise BsrtrackError(f"{path} is not a readable MCAP log: {first}") from None
    import warnings
    warnings.warn(f"{path} ends without its summary (the writer was stopped); read "
                  f"{sum(len(v) for v in out.values())} messages up to the last whole one",
                  stacklevel=2)
    return out
