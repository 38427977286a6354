"""Logs Foxglove shows: every schema and message of serve, SITL and run logs passes
Foxglove's JSON-Schema rules (tests/foxglove_rules.py, after its parseJsonSchema),
and the logs carry Foxglove's pose, scene and log channels."""

import json
import math

import pytest
from foxglove_rules import FoxgloveSchemaError, check_message, parse_json_schema
from strict_json_check import assert_strict_json

pytest.importorskip("mcap")
import bsrtrack as bt  # noqa: E402
from bsrtrack.cli import main  # noqa: E402
from bsrtrack.deploy.mcaplog import SCHEMAS, read_log  # noqa: E402


@pytest.mark.parametrize("field,message", [
    ({"type": ["number", "string"]}, 'Unsupported type ["number", "string"] for f'),
    ({"enum": ["pose", "tick"]}, "Unsupported type null for f"),
    ({"type": "object"}, "Cannot convert undefined or null to object"),
    ({"type": ["object", "null"]}, "Unsupported type"),
    ({"type": "array", "items": {"type": "array", "items": {"type": "number"}}},
     "Unsupported type \"array\" for array item f"),
    ({"oneOf": [{"const": "a"}]}, "oneOf alternatives must have number values"),
])
def test_the_rules_refuse_what_foxglove_refuses(field, message):
    schema = {"type": "object", "properties": {"f": field}}
    with pytest.raises(FoxgloveSchemaError, match=message.replace("[", r"\[").replace(
            "]", r"\]")):
        parse_json_schema(schema, "T")


def test_the_message_check_catches_wrong_types():
    dt = parse_json_schema(SCHEMAS["bsrtrack.Event"], "bsrtrack.Event")
    good = {"t": 1.0, "cause": "c", "action": "enter", "since": None, "detail": "",
            "text": "x", "nonfinite": ["/since=NaN"]}
    check_message(dt, "bsrtrack.Event", good)
    for bad in ({**good, "t": "NaN"}, {**good, "nonfinite": []}, {**good, "extra": 1},
                {**good, "action": 3}):
        with pytest.raises(AssertionError):
            check_message(dt, "bsrtrack.Event", bad)


@pytest.mark.parametrize("name", sorted(SCHEMAS))
def test_every_schema_passes_foxglove_rules(name):
    dt = parse_json_schema(SCHEMAS[name], name)
    assert dt[name], name


def check_log(path):
    """Every channel's schema (as stored in the file) and every message; returns
    ``{topic: (schema name, message count)}``."""
    from mcap.reader import make_reader
    seen = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        parsed = {}
        for schema, channel, message in reader.iter_messages():
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
            if schema.id not in parsed:
                parsed[schema.id] = parse_json_schema(json.loads(schema.data), schema.name)
            msg = json.loads(message.data, parse_constant=lambda c: 1 / 0)  # strict JSON
            check_message(parsed[schema.id], schema.name, msg)
            name, n = seen.get(channel.topic, (schema.name, 0))
            seen[channel.topic] = (name, n + 1)
    return seen


def test_run_log_passes_and_draws_the_run(tmp_path):
    out = tmp_path / "run"
    assert main(["run", "paper-circle", "--set", "simulation.duration=4", "--no-figures",
                 "--mcap", "--out", str(out)]) in (0, 3)
    seen = check_log(out / "run.mcap")
    assert seen["/foxglove/run/pose"] == ("foxglove.PoseInFrame", 200)  # a row per period
    assert seen["/foxglove/run/scene"] == ("foxglove.SceneUpdate", 41)  # path, then 10 Hz
    log = read_log(out / "run.mcap")
    res = bt.load_results(out)
    first = log["/foxglove/run/pose"][10]["pose"]
    assert first["position"]["x"] == res.trace[10, res.names.index("x")]
    psi = res.trace[10, res.names.index("psi")]
    assert first["orientation"]["z"] == pytest.approx(math.sin(psi / 2), abs=1e-15)
    path = log["/foxglove/run/scene"][0]["entities"][0]
    assert path["id"] == "path" and len(path["lines"][0]["points"]) == 201
    robot = log["/foxglove/run/scene"][1]["entities"][0]
    assert robot["id"] == "robot" and len(robot["arrows"]) == 4 and len(robot["spheres"]) == 2


@pytest.mark.timeout(180)
def test_serve_and_sitl_logs_pass_with_a_nan_pose_and_failsafe_events(tmp_path):
    pytest.importorskip("pymavlink")
    from bsrtrack.deploy.loopback import run_loopback
    r = run_loopback("adrc-plus-circle", tmp_path, overrides=["simulation.duration=6"],
                     time_scale=2, sitl_args=["--invalid-at", "2"])
    assert r["rc_serve"] == 0, (tmp_path / "serve.out").read_text()
    serve, sitl = check_log(r["serve_log"]), check_log(r["sitl_log"])
    assert {t: n for t, (n, _) in serve.items()} == {
        "/bsrtrack/meta": "bsrtrack.Meta", "/bsrtrack/input": "bsrtrack.Input",
        "/bsrtrack/period": "bsrtrack.Period", "/bsrtrack/event": "bsrtrack.Event",
        "/foxglove/pose": "foxglove.PoseInFrame", "/foxglove/scene": "foxglove.SceneUpdate",
        "/foxglove/log": "foxglove.Log"}
    assert sitl["/foxglove/sitl/pose"][0] == "foxglove.PoseInFrame"
    assert sitl["/sitl/period"][1] > 250
    log = read_log(r["serve_log"])
    # The invalid pose (x = NaN) arrived as NaN and reads back as NaN, exactly.
    bad = [e for e in log["/bsrtrack/input"] if e["kind"] == "pose" and math.isnan(e["pose"][0])]
    assert len(bad) == 1
    levels = {(m["level"], m["message"]) for m in log["/foxglove/log"]}
    assert any(lv == 3 and "pose_invalid" in text for lv, text in levels)
    assert assert_strict_json(tmp_path) == 2  # serve.json and sitl.json
    # replay re-runs the inputs to the same outputs; log-report's folder reads back.
    assert main(["replay", r["serve_log"]]) == 0
    assert main(["log-report", r["serve_log"], "--no-figures", "--out",
                 str(tmp_path / "report")]) == 0
    rep = bt.load_results(tmp_path / "report")
    assert rep.kind == "log-report" and rep.summary["log"] == r["serve_log"]
    assert assert_strict_json(tmp_path / "report") == 1


def _topics_named(node, out):
    if isinstance(node, dict):
        for k, v in node.items():
            if k in ("topics",) and isinstance(v, dict):
                out.update(v)
            elif k in ("value", "topicPath", "topicToRender") and isinstance(v, str):
                out.add(v.split(".")[0])
            else:
                _topics_named(v, out)
    elif isinstance(node, list):
        for v in node:
            _topics_named(v, out)
    return out


def test_layout_file_is_foxglove_sdks_and_names_only_topics_the_logs_have():
    import importlib.util
    from pathlib import Path

    from bsrtrack.deploy.foxglove import FoxgloveDeriver
    from bsrtrack.deploy.mcaplog import FOXGLOVE_PREFIX, TOPICS
    path = Path(__file__).parent.parent / "docs" / "foxglove" / "bsrtrack.layout.json"
    layout = json.loads(path.read_text())
    known = set(TOPICS) | {t for p in FOXGLOVE_PREFIX.values() for t in FoxgloveDeriver(p).topics}
    named = _topics_named(layout, set())
    assert "/foxglove/scene" in named and named <= known, named - known
    pytest.importorskip("foxglove.layouts")
    spec = importlib.util.spec_from_file_location("make_layout", path.with_name("make_layout.py"))
    make = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(make)
    assert path.read_text() == make.text()  # regenerated by foxglove-sdk as it is


def _free_tcp_port():
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.timeout(120)
def test_live_run_reaches_a_websocket_client_with_every_channel(tmp_path):
    """`bsrtrack run --foxglove PORT`: a WebSocket client speaking Foxglove's protocol
    is advertised every channel, subscribes, and receives messages that pass the rules."""
    pytest.importorskip("foxglove")
    pytest.importorskip("websockets")
    import struct
    import subprocess
    import sys
    import time

    from websockets.sync.client import connect
    port = _free_tcp_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "bsrtrack", "run", "paper-circle", "--set",
         "simulation.duration=4", "--no-figures", "--out", str(tmp_path / "run"),
         "--foxglove", f"127.0.0.1:{port}"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 90
        while True:
            try:
                ws = connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"],
                             open_timeout=2)
                break
            except OSError:
                assert proc.poll() is None and time.monotonic() < deadline, proc.stdout.read()
                time.sleep(0.1)
        with ws:
            info = json.loads(ws.recv(timeout=5))
            assert info["op"] == "serverInfo" and info["name"] == "bsrtrack"
            channels = {}
            while len(channels) < 4:
                adv = json.loads(ws.recv(timeout=5))
                assert adv["op"] == "advertise"
                for ch in adv["channels"]:
                    assert ch["encoding"] == "json" and ch["schemaEncoding"] == "jsonschema"
                    channels[ch["id"]] = (ch["topic"], ch["schemaName"], parse_json_schema(
                        json.loads(ch["schema"]), ch["schemaName"]))
            assert {t for t, _, _ in channels.values()} == {
                "/run/meta", "/run/period", "/foxglove/run/pose", "/foxglove/run/scene"}
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": i, "channelId": cid} for i, cid in enumerate(channels)]}))
            subs = dict(enumerate(channels))
            got = {}
            while got.get("/run/period", 0) < 60:
                frame = ws.recv(timeout=10)
                if isinstance(frame, str):
                    continue  # status and other text ops
                assert frame[0] == 1  # message data: opcode, subscription, time, payload
                sub, _stamp = struct.unpack_from("<IQ", frame, 1)
                topic, name, datatypes = channels[subs[sub]]
                check_message(datatypes, name, json.loads(frame[13:],
                                                          parse_constant=lambda c: 1 / 0))
                got[topic] = got.get(topic, 0) + 1
        assert got["/foxglove/run/pose"] >= 55, got  # with each period
        assert got["/foxglove/run/scene"] >= 10, got  # 10 Hz
    finally:
        proc.wait(timeout=60)
    assert proc.returncode in (0, 3)


def test_bad_foxglove_address_is_one_line(capsys):
    assert main(["run", "paper-circle", "--foxglove", "localhost:notaport"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "give PORT or HOST:PORT" in err
