"""Safety on the link: only the robot drives serve, nothing on the wire blinds it, signing.

The robot, the ground station and the attackers here are pymavlink's own
connections (``mavutil.mavlink_connection``), the tool a lab would use.
"""

import os
import subprocess
import sys
import threading
import time

import pytest

pytest.importorskip("pymavlink")
pytest.importorskip("mcap")

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from bsrtrack.deploy.link import (  # noqa: E402
    Link,
    quaternion_from_yaw,
    read_key,
    split_frames,
    write_key,
)
from bsrtrack.deploy.loopback import free_udp_port  # noqa: E402
from bsrtrack.deploy.mcaplog import read_log  # noqa: E402
from bsrtrack.errors import ConfigError  # noqa: E402

H = 0.02
US = 20000
MISSION_START = 300


def _mav(port, ident, key=None, link_id=0):
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=ident[0],
                                      source_component=ident[1], dialect="common")
    if key is not None:
        conn.setup_signing(key, sign_outgoing=True, link_id=link_id)
    return conn


def _serve(tmp_path, port, *extra, name="serve"):
    cmd = [sys.executable, "-m", "bsrtrack", "serve", "paper-straight-los", "--link",
           f"udpin:127.0.0.1:{port}", "--idle-stop", "1", "--log", str(tmp_path / f"{name}.mcap"),
           "--summary", str(tmp_path / f"{name}.json"), *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    while True:
        line = proc.stdout.readline()
        lines.append(line)
        if "listening on" in line or not line:
            break
    assert "listening on" in line, lines
    return proc


def _pose_at(k):
    """A robot moving along the path at 0.1 m/s (the same poses in every run)."""
    return (-1.0 + 0.002 * k, -2.0 + 0.001 * k, 0.785 + 0.0005 * k)


class _Attacker(threading.Thread):
    """Poses (stamped newer than the robot's), heartbeats and MISSION_START at 50 Hz."""

    def __init__(self, port, ident):
        super().__init__(daemon=True)
        self.conn = _mav(port, ident)
        self.stop = threading.Event()
        self.received = 0

    def run(self):
        k = 0
        while not self.stop.is_set():
            c = self.conn
            stamp = int(time.monotonic() * 1e6) + 5000
            c.mav.att_pos_mocap_send(stamp, quaternion_from_yaw(0.0), 0.5, 0.5, 0.0)
            c.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_SUBMARINE,
                                 mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                 mavutil.mavlink.MAV_STATE_ACTIVE)
            c.mav.command_long_send(1, 191, MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0)
            while c.recv_msg() is not None:
                self.received += 1
            k += 1
            time.sleep(0.02)


def _robot(port, n, *, heartbeat_until=None, ground_at=None, attackers=(), key=None,
           seen=None, base=10**9):
    """Send ``n`` poses at 50 Hz (stamps on the robot's own clock), wait for each reply;
    returns the controls answered, by pose index, and the STATUSTEXTs (``seen`` receives
    every message in order)."""
    robot = _mav(port, (1, 1), key)
    gcs = _mav(port, (255, 190), key, link_id=2)
    replies, text = {}, []
    t0 = time.monotonic()
    started = []
    for k in range(n):
        now = time.monotonic() - t0
        if k % 50 == 0 and (heartbeat_until is None or now < heartbeat_until):
            robot.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_SUBMARINE,
                                     mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                     mavutil.mavlink.MAV_STATE_ACTIVE)
        if k == 5:
            for a in attackers:  # after the robot's first messages: it is known by then
                a.start()
                started.append(a)
        if ground_at is not None and k == ground_at:
            gcs.mav.command_long_send(1, 191, MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0)
        x, y, psi = _pose_at(k)
        robot.mav.att_pos_mocap_send(base + k * US, quaternion_from_yaw(psi), x, y, 0.0)
        deadline = time.monotonic() + 0.015
        while time.monotonic() < deadline:
            m = robot.recv_match(blocking=True, timeout=max(deadline - time.monotonic(), 0))
            if m is None:
                break
            if seen is not None:
                seen.append(m)
            if m.get_type() == "STATUSTEXT":
                text.append(m.text)
            elif m.get_type() == "SET_ACTUATOR_CONTROL_TARGET" and m.time_usec == base + k * US:
                replies[k] = tuple(m.controls)
                break
        time.sleep(max(0.0, t0 + (k + 1) * H - time.monotonic()))
    for a in started:
        a.stop.set()
        a.join()
    return replies, text


def _finish(proc):
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out
    return out


STEADY = ["--failsafe", "pose_timeout=50", "--start-on-command"]


@pytest.mark.timeout(120)
def test_other_senders_change_no_force(tmp_path):
    """Another system/component, and the robot's ids from another port, sending poses,
    heartbeats and MISSION_START at 50 Hz: every force bit for bit as without them, no
    reply to them, all dropped and counted; the start is the ground station's alone."""
    import json
    runs = {}
    for name in ("clean", "attacked"):
        port = free_udp_port()
        proc = _serve(tmp_path, port, *STEADY, name=name)
        attackers = [_Attacker(port, (42, 77)), _Attacker(port, (1, 1))] if name == "attacked" \
            else []
        replies, _ = _robot(port, 150, ground_at=20, attackers=attackers)
        out = _finish(proc)
        runs[name] = (replies, attackers, out)
    clean, attacked = runs["clean"][0], runs["attacked"][0]
    assert len(clean) >= 140, len(clean)
    common = sorted(set(clean) & set(attacked))
    assert len(common) >= 135
    assert all(clean[k] == attacked[k] for k in common)  # float32 controls, bit for bit
    # The reference started at the ground station's command (pose 20), not an attacker's.
    periods = read_log(tmp_path / "attacked.mcap")["/bsrtrack/period"]
    first = next(p for p in periods if p["tracking"])
    assert first["stamp_us"] >= 10**9 + 20 * US
    assert all(a.received == 0 for a in runs["attacked"][1])  # never answered
    dropped = json.loads((tmp_path / "attacked.json").read_text())["dropped"]
    assert dropped["not_the_robot"] > 100
    assert dropped["robot_id_from_another_address"] > 100
    assert dropped["command_not_from_a_ground_station"] > 50
    link = read_log(tmp_path / "attacked.mcap")["/bsrtrack/link"]
    assert any("42:77" in s for m in link for s in m["senders"].values())
    ts = [m["t"] for m in link][:-1]  # and once more at the end
    assert len(ts) >= 2 and all(b - a >= 0.99 for a, b in zip(ts, ts[1:], strict=False))
    assert "dropped" in runs["attacked"][2]


@pytest.mark.timeout(60)
def test_heartbeat_lost_fires_though_others_send_heartbeats(tmp_path):
    port = free_udp_port()
    proc = _serve(tmp_path, port, "--failsafe", "heartbeat_timeout=1", "--failsafe",
                  "pose_timeout=50")
    attackers = [_Attacker(port, (42, 77)), _Attacker(port, (1, 1))]
    _, text = _robot(port, 150, heartbeat_until=0.5, attackers=attackers)
    out = _finish(proc)
    import re
    shown = re.search(r"t = (\d+\.\d+) s: FAILSAFE ENTER heartbeat_lost", out)
    assert shown and float(shown.group(1)) < 10, out  # seconds since the start
    log = read_log(tmp_path / "serve.mcap")
    last_hb = max(e["t"] for e in log["/bsrtrack/input"] if e["kind"] == "heartbeat")
    enter = [e for e in log["/bsrtrack/event"] if e["cause"] == "heartbeat_lost"
             and e["action"] == "enter"]
    assert enter, log["/bsrtrack/event"]
    assert 1.0 < enter[0]["t"] - last_hb <= 1.0 + 1.5 * H
    assert "FAILSAFE ENTER heartbeat_lost" in text


# --- framing ---------------------------------------------------------------

def _frames(n=3, sysid=1):
    from pymavlink.dialects.v20 import common
    mav = common.MAVLink(None, srcSystem=sysid, srcComponent=1)
    return [mav.att_pos_mocap_encode(k, [1, 0, 0, 0], 0.1 * k, 0.0, 0.0).pack(mav)
            for k in range(n)]


def _decode():
    from pymavlink.dialects.v20 import common
    d = common.MAVLink(None)
    return lambda b: d.decode(bytearray(b))


@pytest.mark.parametrize("stray", [b"\xfd", b"\xfe", b"\xfd\x05", b"\x00\xfe\xfd"])
def test_a_stray_byte_costs_no_frame(stray):
    f = _frames(3)
    for data in (stray + f[0] + f[1], f[0] + stray + f[1], f[0] + f[1] + stray):
        msgs, rest, junk = split_frames(data, _decode())
        assert [m.time_usec for m, _ in msgs] == [0, 1] and rest == b""
        assert junk == len(stray)


def test_a_truncated_frame_costs_only_its_datagram():
    f = _frames(3)
    msgs, _, _ = split_frames(f[0][:-5], _decode())
    assert msgs == []
    msgs, _, _ = split_frames(f[1], _decode())  # the next datagram is whole
    assert [m.time_usec for m, _ in msgs] == [1]
    msgs, _, _ = split_frames(f[0][:20] + f[2], _decode())  # cut off, then a whole one
    assert [m.time_usec for m, _ in msgs] == [2]


def test_stream_keeps_a_cut_frame_for_the_next_read_but_not_behind_a_stray_byte():
    f = _frames(3)
    msgs, rest, _ = split_frames(f[0] + f[1][:10], _decode(), stream=True)
    assert [m.time_usec for m, _ in msgs] == [0] and rest == f[1][:10]
    msgs, rest, _ = split_frames(rest + f[1][10:], _decode(), stream=True)
    assert [m.time_usec for m, _ in msgs] == [1]
    msgs, rest, _ = split_frames(b"\xfd" + f[2], _decode(), stream=True)
    assert [m.time_usec for m, _ in msgs] == [2] and rest == b""


def test_work_per_datagram_is_bounded():
    f = _frames(1)[0]
    msgs, _, junk = split_frames(f * 1000, _decode())
    assert len(msgs) == 16 and junk == 984 * len(f)
    t = time.perf_counter()
    split_frames(b"\xfd" * 4096, _decode())  # every byte a candidate start
    assert time.perf_counter() - t < 0.05


# --- signing ---------------------------------------------------------------

def _listen(key):
    port = free_udp_port()
    return Link(f"udpin:127.0.0.1:{port}", (1, 191), key=key), port


def _receive(link, wait=1.0):
    out, t_end = [], time.monotonic() + wait
    while time.monotonic() < t_end:
        batch = link.read()
        if batch is None:
            time.sleep(0.005)
            if out:
                break
            continue
        out += batch
    return out


def _hb(conn):
    conn.mav.heartbeat_send(12, 8, 0, 0, 4)


def test_signing_against_pymavlink():
    key = os.urandom(32)
    link, port = _listen(key)
    try:
        good = _mav(port, (1, 1), key, link_id=3)
        _hb(good)
        got = _receive(link)
        assert [r.type for r in got] == ["HEARTBEAT"] and not link.dropped
        _hb(_mav(port, (1, 1)))  # unsigned
        _hb(_mav(port, (1, 1), os.urandom(32)))  # signed with another key
        assert _receive(link, 0.3) == []
        assert link.dropped["unsigned"] == 1 and link.dropped["bad_signature"] == 1
        # A replay: the same signed bytes again (a recorded packet sent by anyone).
        import socket
        buf = good.mav.heartbeat_encode(12, 8, 0, 0, 4).pack(good.mav)
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.sendto(buf, ("127.0.0.1", port))
        assert len(_receive(link)) == 1
        s.sendto(buf, ("127.0.0.1", port))
        assert _receive(link, 0.3) == [] and link.dropped["replayed"] == 1
        # A forged packet with a far-future timestamp does not lock the true sender out
        # (pymavlink's own check would record its timestamp before the signature).
        forged = bytearray(good.mav.heartbeat_encode(12, 8, 0, 0, 4).pack(good.mav))
        forged[-12:-6] = (2**47).to_bytes(6, "little")
        s.sendto(bytes(forged), ("127.0.0.1", port))
        _hb(good)
        assert [r.type for r in _receive(link)] == ["HEARTBEAT"]
        assert link.dropped["bad_signature"] == 2
        # Our replies are signed so that pymavlink with the key accepts them.
        link.pin(got[0].addr)
        from bsrtrack.deploy.link import send_statustext
        send_statustext(link, "hello", 6)
        m = good.recv_match(type="STATUSTEXT", blocking=True, timeout=2)
        assert m is not None and m.text == "hello" and good.mav.signing.goodsig_count == 1
    finally:
        link.close()


def test_key_files(tmp_path, capsys):
    from bsrtrack.cli import main
    path = tmp_path / "link.key"
    assert main(["keygen", str(path)]) == 0
    assert (path.stat().st_mode & 0o777) == 0o600
    key = read_key(path)
    assert len(key) == 32 and path.read_text().strip() == key.hex()
    assert main(["keygen", str(path)]) == 2  # never replaced
    assert "exists" in capsys.readouterr().err
    path.chmod(0o644)
    with pytest.raises(ConfigError, match="readable or writable by others.*chmod 600"):
        read_key(path)
    short = tmp_path / "short.key"
    short.write_text("abcd")
    short.chmod(0o600)
    with pytest.raises(ConfigError, match="32-byte key as 64 hex digits"):
        read_key(short)
    assert main(["serve", "paper-circle", "--link", "udpin:127.0.0.1:1", "--key",
                 str(tmp_path / "none.key")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot read the key file" in err
    write_key(tmp_path / "b.key")
    assert len(read_key(tmp_path / "b.key")) == 32


@pytest.mark.timeout(120)
def test_serve_and_sitl_run_signed(tmp_path):
    from bsrtrack.deploy.loopback import run_loopback
    key = tmp_path / "k.key"
    write_key(key)
    r = run_loopback("adrc-plus-circle", tmp_path, overrides=["simulation.duration=6"],
                     time_scale=3, sitl_args=["--key", str(key)], serve_args=["--key", str(key)])
    assert r["rc_serve"] == 0 and r["rc_sitl"] in (0, 3), (tmp_path / "sitl.out").read_text()
    assert r["sitl"]["link"]["serve_done"] and r["serve"]["stopped"] == "completed"
    assert r["serve"]["replies"] >= 280 and not r["serve"]["dropped"]
    # A SITL without the key is refused: it hears nothing and says so in one line.
    other = tmp_path / "other.key"
    write_key(other)
    port = free_udp_port()
    proc = _serve(tmp_path, port, "--key", str(key), name="s2")
    out = subprocess.run([sys.executable, "-m", "bsrtrack", "sitl", "paper-straight-los",
                          "--link", f"udpout:127.0.0.1:{port}", "--key", str(other),
                          "--wait-serve", "2"], capture_output=True, text=True, timeout=60)
    proc.send_signal(2)
    serve_out = _finish(proc)
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and "no HEARTBEAT from serve" in out.stderr
    assert "bad_signature" in serve_out


# --- stopping --------------------------------------------------------------

def _robot_in_background(port, n):
    seen = []
    th = threading.Thread(target=_robot, args=(port, n), kwargs={"seen": seen}, daemon=True)
    th.start()
    return th, seen


@pytest.mark.timeout(60)
@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT"])
def test_a_signal_sends_the_safe_output_and_a_statustext(tmp_path, sig):
    import json
    import signal
    port = free_udp_port()
    proc = _serve(tmp_path, port, "--failsafe", "pose_timeout=50")
    th, seen = _robot_in_background(port, 150)
    time.sleep(1.5)
    proc.send_signal(getattr(signal, sig))
    out = _finish(proc)
    th.join()
    forces = [m for m in seen if m.get_type() == "SET_ACTUATOR_CONTROL_TARGET"]
    stop = [i for i, m in enumerate(seen) if m.get_type() == "STATUSTEXT"
            and m.text.startswith(f"STOP serve {sig}")]
    assert stop, [m.text for m in seen if m.get_type() == "STATUSTEXT"]
    assert sum(1 for m in forces if m.controls[0] != forces[-1].controls[0]) > 20  # it tracked
    # The last command the robot got is the safe output: every propeller at f_static.
    import bsrtrack as bt
    th_ = bt.load_scenario("paper-straight-los").thrusters
    safe = [th_.f_static / th_.f_max] * 4
    assert list(forces[-1].controls[:4]) == pytest.approx(safe, abs=1e-7)
    summary = json.loads((tmp_path / "serve.json").read_text())
    assert summary["stopped"] == ("interrupted" if sig == "SIGINT" else "terminated")
    assert summary["stopped_detail"] == ("" if sig == "SIGINT" else "terminated by SIGTERM")
    assert read_log(tmp_path / "serve.mcap")["/bsrtrack/period"]  # closed whole
    assert ("interrupted" if sig == "SIGINT" else "terminated by SIGTERM") in out


@pytest.mark.timeout(60)
def test_a_killed_serve_leaves_a_log_readable_to_its_last_period(tmp_path):
    import signal
    import warnings
    port = free_udp_port()
    proc = _serve(tmp_path, port, "--failsafe", "pose_timeout=50")
    th, seen = _robot_in_background(port, 150)
    time.sleep(1.5)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    answered = [m.time_usec for m in seen if m.get_type() == "SET_ACTUATOR_CONTROL_TARGET"]
    th.join()
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        periods = read_log(tmp_path / "serve.mcap")["/bsrtrack/period"]
    assert any("ends without its summary" in str(x.message) for x in w)
    # Every reply the robot got before the kill is in the log (at most the one being
    # written when it died is missing).
    logged = {p["stamp_us"] for p in periods}
    assert len(answered) > 30 and len(set(answered) - logged) <= 1
    from bsrtrack.cli import main
    assert main(["log-report", str(tmp_path / "serve.mcap"), "--out", str(tmp_path / "rep"),
                 "--no-figures"]) == 0
    assert (tmp_path / "rep" / "REPORT.md").exists()
    assert main(["replay", str(tmp_path / "serve.mcap")]) == 0


@pytest.mark.timeout(60)
def test_a_signed_robot_may_come_back_from_another_port(tmp_path):
    """With a key, the robot's address follows its signed packets (a reboot changes its
    source port); without one it is pinned, and the other port's poses are dropped."""
    import json
    key = tmp_path / "k.key"
    write_key(key)
    for signed in (True, False):
        port = free_udp_port()
        extra = ["--key", str(key)] if signed else []
        proc = _serve(tmp_path, port, "--failsafe", "pose_timeout=50", *extra,
                      name=f"s{signed}")
        k = read_key(key) if signed else None
        first, _ = _robot(port, 30, key=k)
        # A new socket (another source port), its clock going on.
        second, _ = _robot(port, 30, key=k, base=10**9 + 32 * US)
        _finish(proc)
        assert len(first) >= 15
        dropped = json.loads((tmp_path / f"s{signed}.json").read_text())["dropped"]
        if signed:
            assert len(second) >= 15 and not dropped
        else:
            assert not second and dropped["robot_id_from_another_address"] >= 30
