"""MCAP logs with JSON messages and JSON Schemas that Foxglove's parser accepts.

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

The SITL's log (``bsrtrack sitl --log``) has ``/sitl/meta`` and
``/sitl/period`` (``bsrtrack.SitlPeriod``: true state, pose sent or why not,
forces applied, their stamp, whether the reply came in time, ``e_d``,
``e_theta``).

Beside these, every log carries Foxglove's well-known ``foxglove.PoseInFrame``,
``foxglove.SceneUpdate`` and (serve) ``foxglove.Log`` channels, derived from
the messages above (`bsrtrack.deploy.foxglove`), so Foxglove's 3D panel
shows the robot, the path, the reference point and the thrusts.

Every schema has one JSON type per field (Foxglove's ``parseJsonSchema``
refuses unions such as ``["number", "string"]``, an ``enum`` without a
``type`` and an object without ``properties``).  Messages are strict JSON
(`bsrtrack.io.strict_json`): a non-finite number is ``null`` and listed in
the message's ``nonfinite`` array as ``"POINTER=VALUE"`` (e.g.
``"/pose/0=NaN"``), so a number field holds a number or ``null``; a field
without a value (Python's None) is left out.  `read_log` restores the exact
floats.  Floats are written with Python's shortest round-tripping repr, so a
log reproduces every float64 exactly.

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
from ..io import NONFINITE_KEY, json_dumps, restore_nonfinite
from ..kernels.outputs import DIAG_NAMES
from .foxglove import SCHEMAS as FOXGLOVE_SCHEMAS
from .foxglove import FoxgloveDeriver

__all__ = ["LogWriter", "read_log", "write_run_log", "SCHEMAS", "TOPICS", "encode_message",
           "decode_floats"]

_NUM = {"type": "number"}
_VEC = {"type": "array", "items": _NUM}
#: A dict written as it is (the scenario, the failsafe configuration): Foxglove
#: shows it in its raw view; its fields are not typed here.
_FREE = {"type": "object", "properties": {}}
_STR = {"type": "string"}


def _enum(*values):
    return {"type": "string", "enum": list(values)}


def _schema(title, props, required=None):
    props = {**props, NONFINITE_KEY: {"type": "array", "items": _STR}}
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title,
            "type": "object", "properties": props,
            "required": list(required or [p for p in props if p != NONFINITE_KEY])}


_INT_PAIR = {"type": "array", "items": {"type": "integer"}}
_OPTIONS = {"type": "object", "properties": {
    "link": _STR, "start_on_command": {"type": "boolean"}, "start_at": _NUM,
    "t_start": _NUM, "wall_start_unix": _NUM, "robot_id": _INT_PAIR,
    # Foxglove's parser takes no array of arrays: "SYSTEM:COMPONENT" strings.
    "ground_ids": {"type": "array", "items": _STR}, "signed": {"type": "boolean"},
    "time_scale": _NUM, "period": _NUM, "reply_wait": _NUM}}
_INTERNALS = {"type": "object", "properties": dict.fromkeys(
    ("tau_u_dem", "tau_r_dem", "tau_u", "tau_r", "scale", "psi_d", *DIAG_NAMES), _NUM)}


#: JSON Schema of each message type, by schema name.
SCHEMAS = {
    "bsrtrack.Meta": _schema("bsrtrack.Meta", {
        "kind": _enum("serve", "sitl", "run"), "version": {"type": "string"},
        "scenario": _FREE, "config": _FREE, "options": _OPTIONS},
        ["kind", "version", "scenario"]),
    "bsrtrack.Input": _schema("bsrtrack.Input", {
        "seq": {"type": "integer"}, "kind": _enum("pose", "tick", "heartbeat", "start", "sent"),
        "t": _NUM, "stamp_us": {"type": "integer"}, "pose": _VEC,
        "t_recv": _NUM, "t_sent": _NUM, "cpu": _NUM}, ["seq", "kind", "t"]),
    "bsrtrack.Period": _schema("bsrtrack.Period", {
        "seq": {"type": "integer"}, "stamp_us": {"type": "integer"}, "t_recv": _NUM,
        "t_sent": _NUM, "compute": _NUM, "age": _NUM, "late": {"type": "boolean"},
        "mode": {"type": "string"}, "failsafe": {"type": "array", "items": {"type": "string"}},
        "tracking": {"type": "boolean"}, "t_ref": _NUM, "reference": _VEC, "pose": _VEC,
        "forces": _VEC, "controls": _VEC, "internals": _INTERNALS},
        ["seq", "stamp_us", "t_recv", "t_sent", "mode", "tracking", "forces", "controls"]),
    "bsrtrack.Event": _schema("bsrtrack.Event", {
        "t": _NUM, "cause": {"type": "string"}, "action": _enum("enter", "exit"),
        "since": _NUM, "detail": {"type": "string"}, "text": {"type": "string"}}),
    "bsrtrack.SitlPeriod": _schema("bsrtrack.SitlPeriod", {
        "k": {"type": "integer"}, "t": _NUM, "stamp_us": {"type": "integer"},
        "state": _VEC, "pose": _VEC, "sent": {"type": "string"}, "forces": _VEC,
        "forces_stamp_us": {"type": "integer"}, "on_time": {"type": "boolean"},
        "t_ref": _NUM, "e_d": _NUM, "e_theta": _NUM}),
    "bsrtrack.Link": _schema("bsrtrack.Link", {
        "t": _NUM, "dropped": _FREE, "senders": _FREE, "total": _FREE}),
    "bsrtrack.RunPeriod": _schema("bsrtrack.RunPeriod", {
        "k": {"type": "integer"}, "t": _NUM, "state": _VEC, "reference": _VEC, "forces": _VEC,
        "e_d": _NUM, "e_theta": _NUM}),
    **FOXGLOVE_SCHEMAS,
}

TOPICS = {"/bsrtrack/meta": "bsrtrack.Meta", "/bsrtrack/input": "bsrtrack.Input",
          "/bsrtrack/period": "bsrtrack.Period", "/bsrtrack/event": "bsrtrack.Event",
          "/bsrtrack/link": "bsrtrack.Link",
          "/sitl/meta": "bsrtrack.Meta", "/sitl/period": "bsrtrack.SitlPeriod",
          "/run/meta": "bsrtrack.Meta", "/run/period": "bsrtrack.RunPeriod"}
#: Where each log's Foxglove channels go, by the prefix of its own topics.
FOXGLOVE_PREFIX = {"/bsrtrack": "/foxglove", "/sitl": "/foxglove/sitl", "/run": "/foxglove/run"}

_NONFINITE = {"NaN": math.nan, "Infinity": math.inf, "-Infinity": -math.inf}


def _drop_none(schema, msg):
    """``msg`` without the None values of its typed fields (recursively)."""
    props = schema.get("properties") or {}
    if not props:
        return msg
    out = {}
    for k, v in msg.items():
        sub = props.get(k)
        if v is None and sub is not None and "type" in sub:
            continue
        if isinstance(v, dict) and sub is not None and sub.get("type") == "object":
            v = _drop_none(sub, v)
        out[k] = v
    return out


def encode_message(schema_name, message):
    """``message`` as the JSON text of a log message of schema ``schema_name``:
    typed fields without a value left out, non-finite numbers as ``null`` listed
    under ``nonfinite`` (`bsrtrack.io.strict_json`)."""
    if schema_name.startswith("bsrtrack.") and any(
            v is None or isinstance(v, dict) for v in message.values()):
        message = _drop_none(SCHEMAS[schema_name], message)
    return json_dumps(message, indent=None, separators=(",", ":"))


def decode_floats(obj):
    """Strings ``"NaN"``, ``"Infinity"``, ``"-Infinity"`` (logs of earlier versions) as
    floats."""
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
    live : str or int, optional
        Also publish every message to a Foxglove WebSocket server on this
        ``PORT`` or ``HOST:PORT`` (`bsrtrack.deploy.foxglove.LiveView`); with
        ``path`` None, publish only.
    """

    def __init__(self, path, topics, overwrite=False, live=None):
        topics = list(topics)
        # The anchor: log times are monotonic, shown as wall-clock times.
        self.wall_start_ns = time.time_ns()
        self._mono_start_ns = time.monotonic_ns()
        self.live = None
        self.closed = False
        self._seq = 0
        self._schema_of, every = self._topics(topics)
        self._w = None
        if path is not None:
            self._open(path, every, overwrite)
        if live is not None:
            from .foxglove import LiveView
            try:
                self.live = LiveView(live, every, SCHEMAS)
            except BaseException:
                self.abort()
                raise

    def _open(self, path, every, overwrite):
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
        # No chunks: each message reaches the file when written (a chunk would hold the
        # last second or so in memory until it is full).
        self._w = mcap.writer.Writer(self._fh, use_chunking=False)
        self._w.start(profile="", library=f"bsrtrack {__version__}")
        self._channels = {}
        schema_ids = {}
        for topic, name in every.items():
            if name not in schema_ids:
                schema_ids[name] = self._w.register_schema(
                    name=name, encoding="jsonschema",
                    data=json.dumps(SCHEMAS[name]).encode())
            self._channels[topic] = self._w.register_channel(
                topic=topic, message_encoding="json", schema_id=schema_ids[name])
        self._fh.flush()

    def _topics(self, topics):
        """Schema name of every topic written: the given ones and the Foxglove ones
        derived from them (one deriver per source: /bsrtrack, /sitl, /run)."""
        self._derivers = {src: FoxgloveDeriver(FOXGLOVE_PREFIX[src])
                          for src in sorted({t.rsplit("/", 1)[0] for t in topics})}
        every = {t: TOPICS[t] for t in topics}
        for d in self._derivers.values():
            every.update(d.topics)
        return dict(every), every

    def write(self, topic, message, log_time=None):
        """Append ``message`` (a dict) on ``topic``, stamped with the monotonic clock
        anchored to the wall clock (or ``log_time`` [ns]), and the Foxglove messages
        derived from it; each is handed to the operating system as it is written."""
        now = (self.wall_start_ns + time.monotonic_ns() - self._mono_start_ns
               if log_time is None else int(log_time))
        self._add(topic, message, now)
        deriver = self._derivers.get(topic.rsplit("/", 1)[0])
        if deriver is not None:
            for t, m in deriver.derive(topic, message, now):
                self._add(t, m, now)

    def _add(self, topic, message, now):
        data = encode_message(self._schema_of[topic], message).encode()
        self._seq += 1
        if self._w is not None:
            self._w.add_message(self._channels[topic], log_time=now, data=data,
                                publish_time=now, sequence=self._seq)
            self._fh.flush()
        if self.live is not None:
            self.live.publish(topic, data, now)

    def close(self):
        """Write the summary and close the file."""
        if self.closed:
            return
        self.closed = True
        if self.live is not None:
            self.live.close()
        if self._w is None:
            return
        self._w.finish()
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self._fh.close()

    def abort(self):
        """Close the file as it is (readable, without its summary)."""
        if not self.closed:
            self.closed = True
            if self.live is not None:
                self.live.close()
            if self._w is None:
                return
            self._fh.close()


RUN_TOPICS = ("/run/meta", "/run/period")


def write_run_log(path, res, every=1, overwrite=False, live=None):
    """An MCAP log of a simulated run (``bsrtrack run --mcap``): ``/run/meta`` (the
    scenario), ``/run/period`` (``bsrtrack.RunPeriod``: period ``k``, ``t`` [s], true
    ``state`` [x, y, psi, u, v, r], ``reference`` row, ``forces`` [N], ``e_d`` [m],
    ``e_theta`` [rad]) every ``every`` recorded rows, and the Foxglove channels
    ``/foxglove/run/pose`` and ``/foxglove/run/scene``.  Log times are the run's
    simulated times from the moment of writing, so Foxglove plays it back at the
    simulated pace.

    ``live`` (``PORT`` or ``HOST:PORT``): publish the same messages to a Foxglove
    WebSocket server instead, paced at the simulated time (``path`` None: no file).
    """
    from .._version import __version__
    names = list(res.names)
    col = {n: names.index(n) for n in names}
    state = [col[n] for n in ("x", "y", "psi", "u", "v", "r")]
    ref = [col[n] for n in ("xr", "yr", "vxr", "vyr", "axr", "ayr", "psir", "rr") if n in col]
    forces = [col[f"f{i}"] for i in range(1, 5)]
    t0 = time.time_ns()
    w = LogWriter(path, RUN_TOPICS, overwrite=overwrite, live=live)
    try:
        w.write("/run/meta", {"kind": "run", "version": __version__,
                              "scenario": res.scenario.to_dict(),
                              "options": {"period": res.scenario.simulation.period}},
                log_time=t0)
        tr = res.trace
        for k in range(0, len(tr), max(int(every), 1)):
            row = tr[k]
            t = float(row[col["t"]])
            if live is not None:  # at the simulated pace
                time.sleep(max(0.0, t0 * 1e-9 + t - time.time()))
            w.write("/run/period", {
                "k": k, "t": t, "state": row[state], "reference": row[ref],
                "forces": row[forces], "e_d": float(row[col["e_d"]]),
                "e_theta": float(row[col["e_theta"]])}, log_time=t0 + int(round(t * 1e9)))
        w.close()
    except BaseException:
        w.abort()
        raise
    return None if path is None else Path(path)


def read_log(path):
    """Messages of an MCAP log by topic, in the order written (``mcap``'s reader).

    Returns a dict ``topic -> list of dicts`` (non-finite values restored).  A
    log whose writer was killed (no summary at its end) is read up to its last
    whole message, with a warning.
    """
    mcap = _import_mcap()
    path = Path(path)
    if not path.is_file():
        raise BsrtrackError(f"log {path} does not exist")

    def read(make, out):
        """Every message by topic, read with ``make(file)`` into ``out`` (kept on error)."""
        with open(path, "rb") as fh:
            for _schema, channel, message in make(fh).iter_messages(log_time_order=False):
                out.setdefault(channel.topic, []).append(
                    restore_nonfinite(decode_floats(json.loads(message.data))))
        return out

    try:
        return read(mcap.reader.make_reader, {})
    except Exception as exc:  # the mcap library raises its own types for damaged files
        if isinstance(exc, BsrtrackError):
            raise
        first = exc
    # No summary at the end (the writer was killed): read the records in order up to the
    # last whole one.
    out = {}
    try:
        read(mcap.reader.NonSeekingReader, out)
    except Exception:  # noqa: BLE001 - the truncated tail
        pass
    if not out:
        raise BsrtrackError(f"{path} is not a readable MCAP log: {first}") from None
    import warnings
    warnings.warn(f"{path} ends without its summary (the writer was stopped); read "
                  f"{sum(len(v) for v in out.values())} messages up to the last whole one",
                  stacklevel=2)
    return out
