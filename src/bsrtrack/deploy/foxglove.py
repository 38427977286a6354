"""Foxglove's well-known schemas, JSON-encoded, derived from bsrtrack's own log messages.

Foxglove's 3D panel draws a channel when its schema is one of Foxglove's
message types, named as Foxglove names them.  Beside its own topics, a log
(`bsrtrack.deploy.mcaplog.LogWriter`) therefore carries

``PREFIX/pose`` (``foxglove.PoseInFrame``)
    the robot's pose in frame ``world`` (serve: the camera pose it received;
    SITL and run: the true pose), z = 0, heading about +z;
``PREFIX/scene`` (``foxglove.SceneUpdate``)
    entity ``path`` once (the scenario's reference over its duration, a
    line strip), and every fifth period (10 Hz at 50 Hz) entity ``robot``: a
    sphere at the robot
    (diameter 0.3 m, display size), a sphere at the reference point, and the
    four propeller thrusts as arrows along the body's surge axis, each on the
    side its yaw moment implies (eq. 5), of length ``0.2 m x f_i / f_max``,
    pointing where propeller ``i`` pushes;
``PREFIX/log`` (``foxglove.Log``, serve only)
    every failsafe entry (level WARNING) and exit (INFO), its STATUSTEXT as
    the message.

``PREFIX`` is ``/foxglove`` in a serve log, ``/foxglove/sitl`` in the SITL's
and ``/foxglove/run`` in a run's.  The JSON Schemas follow Foxglove's message
definitions (https://docs.foxglove.dev/docs/sdk/schemas), with the fields
these messages use; timestamps are ``{sec, nsec}`` of the message's log time.
"""

import math

import numpy as np

__all__ = ["SCHEMAS", "FoxgloveDeriver", "LEVEL_INFO", "LEVEL_WARNING"]

LEVEL_INFO, LEVEL_WARNING = 2, 3
_NUM = {"type": "number"}


def _obj(title, props):
    return {"title": title, "type": "object", "properties": props}


_TIME = {"type": "object", "title": "time", "properties": {
    "sec": {"type": "integer", "minimum": 0},
    "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}
_DURATION = {"type": "object", "title": "duration", "properties": {
    "sec": {"type": "integer"}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}
_VEC3 = _obj("foxglove.Vector3", {"x": _NUM, "y": _NUM, "z": _NUM})
_POINT3 = _obj("foxglove.Point3", {"x": _NUM, "y": _NUM, "z": _NUM})
_QUAT = _obj("foxglove.Quaternion", {"x": _NUM, "y": _NUM, "z": _NUM, "w": _NUM})
_POSE = _obj("foxglove.Pose", {"position": _VEC3, "orientation": _QUAT})
_COLOR = _obj("foxglove.Color", {"r": _NUM, "g": _NUM, "b": _NUM, "a": _NUM})
_ARROW = _obj("foxglove.ArrowPrimitive", {
    "pose": _POSE, "shaft_length": _NUM, "shaft_diameter": _NUM, "head_length": _NUM,
    "head_diameter": _NUM, "color": _COLOR})
_SPHERE = _obj("foxglove.SpherePrimitive", {"pose": _POSE, "size": _VEC3, "color": _COLOR})
_CUBE = _obj("foxglove.CubePrimitive", {"pose": _POSE, "size": _VEC3, "color": _COLOR})
_CYLINDER = _obj("foxglove.CylinderPrimitive", {
    "pose": _POSE, "size": _VEC3, "bottom_scale": _NUM, "top_scale": _NUM, "color": _COLOR})
_LINE = _obj("foxglove.LinePrimitive", {
    "type": {"title": "foxglove.LineType", "oneOf": [
        {"title": "LINE_STRIP", "const": 0}, {"title": "LINE_LOOP", "const": 1},
        {"title": "LINE_LIST", "const": 2}]},
    "pose": _POSE, "thickness": _NUM, "scale_invariant": {"type": "boolean"},
    "points": {"type": "array", "items": _POINT3}, "color": _COLOR,
    "colors": {"type": "array", "items": _COLOR},
    "indices": {"type": "array", "items": {"type": "integer", "minimum": 0}}})
_TEXT = _obj("foxglove.TextPrimitive", {
    "pose": _POSE, "billboard": {"type": "boolean"}, "font_size": _NUM,
    "scale_invariant": {"type": "boolean"}, "color": _COLOR, "text": {"type": "string"}})
_TRIANGLES = _obj("foxglove.TriangleListPrimitive", {
    "pose": _POSE, "points": {"type": "array", "items": _POINT3}, "color": _COLOR,
    "colors": {"type": "array", "items": _COLOR},
    "indices": {"type": "array", "items": {"type": "integer", "minimum": 0}}})
_MODEL = _obj("foxglove.ModelPrimitive", {
    "pose": _POSE, "scale": _VEC3, "color": _COLOR, "override_color": {"type": "boolean"},
    "url": {"type": "string"}, "media_type": {"type": "string"},
    "data": {"type": "string", "contentEncoding": "base64"}})
_KV = _obj("foxglove.KeyValuePair", {"key": {"type": "string"}, "value": {"type": "string"}})
_ENTITY = _obj("foxglove.SceneEntity", {
    "timestamp": _TIME, "frame_id": {"type": "string"}, "id": {"type": "string"},
    "lifetime": _DURATION, "frame_locked": {"type": "boolean"},
    "metadata": {"type": "array", "items": _KV},
    "arrows": {"type": "array", "items": _ARROW}, "cubes": {"type": "array", "items": _CUBE},
    "spheres": {"type": "array", "items": _SPHERE},
    "cylinders": {"type": "array", "items": _CYLINDER},
    "lines": {"type": "array", "items": _LINE},
    "triangles": {"type": "array", "items": _TRIANGLES},
    "texts": {"type": "array", "items": _TEXT}, "models": {"type": "array", "items": _MODEL}})
_DELETION = _obj("foxglove.SceneEntityDeletion", {
    "timestamp": _TIME,
    "type": {"title": "foxglove.SceneEntityDeletionType", "oneOf": [
        {"title": "MATCHING_ID", "const": 0}, {"title": "ALL", "const": 1}]},
    "id": {"type": "string"}})

#: JSON Schemas of the Foxglove message types the logs use, by schema name.
SCHEMAS = {
    "foxglove.PoseInFrame": _obj("foxglove.PoseInFrame", {
        "timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE}),
    "foxglove.SceneUpdate": _obj("foxglove.SceneUpdate", {
        "deletions": {"type": "array", "items": _DELETION},
        "entities": {"type": "array", "items": _ENTITY}}),
    "foxglove.Log": _obj("foxglove.Log", {
        "timestamp": _TIME,
        "level": {"title": "foxglove.LogLevel", "oneOf": [
            {"title": n, "const": i} for i, n in enumerate(
                ("UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL"))]},
        "message": {"type": "string"}, "name": {"type": "string"},
        "file": {"type": "string"}, "line": {"type": "integer", "minimum": 0}}),
}

# eq. (5): propeller i pushes along surge with _SURGE[i] and turns with _TURN[i] a.
_SURGE = np.array([-1.0, 1.0, 1.0, -1.0])
_TURN = np.array([-1.0, 1.0, -1.0, 1.0])
_BODY_R = 0.15  # [m] drawn radius of the robot
_ARROW_LEN = 0.2  # [m] arrow length at f_max
_PROP_X = np.array([-0.5, 0.5, 0.5, -0.5]) * _BODY_R  # along the body (drawing only)
_PROP_Y = -_TURN / _SURGE * 0.7 * _BODY_R  # the side its yaw moment implies


def _stamp(ns):
    return {"sec": int(ns // 1_000_000_000), "nsec": int(ns % 1_000_000_000)}


def _pose(x, y, psi, digits=None):
    """A foxglove.Pose at (x, y, 0) turned by ``psi`` about +z; ``digits``: rounded (the
    scene's display geometry, to keep its messages short)."""
    v = (float(x), float(y), math.sin(psi / 2), math.cos(psi / 2))
    if digits is not None:
        v = tuple(round(a, digits) for a in v)
    return {"position": {"x": v[0], "y": v[1], "z": 0.0},
            "orientation": {"x": 0.0, "y": 0.0, "z": v[2], "w": v[3]}}


def _colour(r, g, b, a=1.0):
    return {"r": r, "g": g, "b": b, "a": a}


def _entity(ns, eid, **parts):
    out = {"timestamp": _stamp(ns), "frame_id": "world", "id": eid,
           "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False, "metadata": []}
    for kind in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts",
                 "models"):
        out[kind] = parts.get(kind, [])
    return out


def _finite(*v):
    return all(isinstance(a, (int, float)) and math.isfinite(a) for a in v)


class FoxgloveDeriver:
    """Turns a log's own messages into Foxglove's well-known ones (see the module doc).

    Parameters
    ----------
    prefix : str
        ``/foxglove``, ``/foxglove/sitl`` or ``/foxglove/run``.
    """

    #: The scene is sent every this many periods (the pose every period).
    SCENE_EVERY = 5

    def __init__(self, prefix):
        self.prefix = prefix
        self.f_max = 2.0
        self._periods = 0
        self.topics = {f"{prefix}/pose": "foxglove.PoseInFrame",
                       f"{prefix}/scene": "foxglove.SceneUpdate"}
        if prefix == "/foxglove":
            self.topics[f"{prefix}/log"] = "foxglove.Log"

    def derive(self, topic, msg, ns):
        """``[(topic, message), ...]`` of Foxglove messages for ``msg`` on ``topic``."""
        kind = topic.rsplit("/", 1)[-1]
        if kind == "meta":
            return self._meta(msg, ns)
        if kind == "event" and f"{self.prefix}/log" in self.topics:
            return [(f"{self.prefix}/log", {
                "timestamp": _stamp(ns),
                "level": LEVEL_WARNING if msg.get("action") == "enter" else LEVEL_INFO,
                "message": str(msg.get("text", "")), "name": "bsrtrack serve",
                "file": "", "line": 0})]
        if kind == "period":
            def as_list(v):
                return None if v is None else [float(a) for a in np.asarray(v).ravel()]
            return self._period(as_list(msg.get("state", msg.get("pose"))),
                                as_list(msg.get("reference")), as_list(msg.get("forces")), ns)
        return []

    def _meta(self, msg, ns):
        from ..scenario import scenario_from_dict
        try:
            sc = scenario_from_dict(msg["scenario"])
        except Exception:  # a meta without a scenario draws no path (nothing else changes)
            return []
        self.f_max = float(sc.thrusters.f_max)
        s = sc.simulation
        t = np.linspace(0.0, s.duration, min(s.n_steps + 1, 2001))
        table = sc.trajectory.table(t)
        points = [{"x": round(float(x), 6), "y": round(float(y), 6), "z": 0.0}
                  for x, y in table[:, :2]]
        line = {"type": 0, "pose": _pose(0, 0, 0), "thickness": 0.02, "scale_invariant": False,
                "points": points, "color": _colour(0.6, 0.6, 0.6), "colors": [], "indices": []}
        return [(f"{self.prefix}/scene", {"deletions": [], "entities": [
            _entity(ns, "path", lines=[line])]})]

    def _period(self, pose, ref, forces, ns):
        if not pose or len(pose) < 3 or not _finite(*pose[:3]):
            return []
        x, y, psi = (float(v) for v in pose[:3])
        out = [(f"{self.prefix}/pose", {"timestamp": _stamp(ns), "frame_id": "world",
                                        "pose": _pose(x, y, psi)})]
        self._periods += 1
        if (self._periods - 1) % self.SCENE_EVERY:
            return out
        d = 2 * _BODY_R
        spheres = [{"pose": _pose(x, y, psi, 6), "size": {"x": d, "y": d, "z": d},
                    "color": _colour(0.0, 0.45, 0.7, 0.6)}]
        if ref is not None and len(ref) >= 2 and _finite(*ref[:2]):
            spheres.append({"pose": _pose(ref[0], ref[1], 0.0, 6),
                            "size": {"x": 0.06, "y": 0.06, "z": 0.06},
                            "color": _colour(0.9, 0.62, 0.0)})
        arrows = []
        c, s = math.cos(psi), math.sin(psi)
        if forces is not None and len(forces) == 4:
            for i, f in enumerate(forces):
                if not _finite(f):
                    continue
                px, py = x + c * _PROP_X[i] - s * _PROP_Y[i], y + s * _PROP_X[i] + c * _PROP_Y[i]
                heading = psi if _SURGE[i] > 0 else psi + math.pi
                length = _ARROW_LEN * max(float(f), 0.0) / self.f_max
                length = round(length, 6)
                arrows.append({"pose": _pose(px, py, heading, 6),
                               "shaft_length": round(0.7 * length, 6),
                               "shaft_diameter": 0.01, "head_length": round(0.3 * length, 6),
                               "head_diameter": 0.025, "color": _colour(0.84, 0.37, 0.0)})
        out.append((f"{self.prefix}/scene", {"deletions": [], "entities": [
            _entity(ns, "robot", spheres=spheres, arrows=arrows)]}))
        return out


class LiveView:
    """A Foxglove WebSocket server (foxglove-sdk) publishing a log's channels live.

    Foxglove connects to ``ws://HOST:PORT`` (*Open connection -> Foxglove
    WebSocket*) and sees the same channels, with the same JSON Schemas and
    messages, as the MCAP log holds.  Needs ``pip install "bsrtrack[foxglove]"``.

    Parameters
    ----------
    address : str or int
        ``PORT`` or ``HOST:PORT`` (default host 127.0.0.1; ``0.0.0.0`` serves every
        interface; port 0 picks a free one, see `port`).
    topics : dict of str -> str
        Topic -> schema name (`bsrtrack.deploy.mcaplog.SCHEMAS`).
    schemas : dict
        The JSON Schemas by name.
    """

    def __init__(self, address, topics, schemas):
        from ..errors import BsrtrackError
        try:
            import foxglove
        except ImportError:
            raise BsrtrackError('--foxglove needs foxglove-sdk: pip install "bsrtrack[foxglove]"'
                                ) from None
        host, port = parse_address(address)
        import json
        self._ctx = foxglove.Context()
        try:
            self.server = foxglove.start_server(name="bsrtrack", host=host, port=port,
                                                context=self._ctx)
        except Exception as exc:  # the SDK raises its own error types
            raise BsrtrackError(f"--foxglove {address}: cannot start the server: {exc}"
                                ) from None
        self._channels = {
            t: foxglove.Channel(t, schema=foxglove.Schema(
                name=name, encoding="jsonschema", data=json.dumps(schemas[name]).encode()),
                message_encoding="json", context=self._ctx)
            for t, name in topics.items()}

    @property
    def port(self):
        """The port the server listens on."""
        return self.server.port

    def publish(self, topic, data, log_time):
        """Publish ``data`` (the encoded JSON message) on ``topic`` at ``log_time`` [ns]."""
        self._channels[topic].log(data, log_time=log_time)

    def close(self):
        for ch in self._channels.values():
            ch.close()
        self.server.stop()


def parse_address(address):
    """``PORT`` or ``HOST:PORT`` as ``(host, port)``; a bad one is a one-line error."""
    from ..errors import ConfigError
    text = str(address)
    host, _, port = text.rpartition(":")
    try:
        port = int(port)
    except ValueError:
        port = -1
    if not 0 <= port <= 65535:
        raise ConfigError(f"--foxglove {text!r}: give PORT or HOST:PORT, e.g. 8765 or "
                          "0.0.0.0:8765")
    return host or "127.0.0.1", port
