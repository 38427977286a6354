"""Ground stations: the SITL is a vehicle to them, and a run routed through MAVProxy
(the SITL as MAVProxy's master, serve on one of its --out links) tracks as the
direct run does (within the bounds the direct run's test sets around simulate)."""

import shutil
import subprocess
import sys
import threading
import time

import pytest

pytest.importorskip("pymavlink")
pytest.importorskip("mcap")

from bsrtrack.deploy.loopback import _wait_for, free_udp_port  # noqa: E402
from bsrtrack.deploy.report import summarize_log  # noqa: E402

ON_PATH = ["simulation.duration=40", "simulation.steady_window=20",
           "initial.pose=[1.0, 0.0, 1.5707963267948966]"]


def test_sitl_heartbeat_is_a_vehicle_and_serve_is_a_companion():
    from pymavlink import mavutil
    from pymavlink.dialects.v20 import common as c

    from bsrtrack.deploy.link import send_heartbeat
    mav = c.MAVLink(None, srcSystem=1, srcComponent=1)
    conn = type("Conn", (), {"mav": mav})()
    robot = mav.parse_char(send_heartbeat(conn, robot=True, send=False))
    ctrl = mav.parse_char(send_heartbeat(conn, robot=False, send=False))
    assert robot.type == c.MAV_TYPE_SUBMARINE and robot.autopilot == c.MAV_AUTOPILOT_GENERIC
    # pymavlink's (and MAVProxy's) test for "a vehicle": not a GCS, autopilot not INVALID.
    assert robot.autopilot != mavutil.mavlink.MAV_AUTOPILOT_INVALID
    assert ctrl.autopilot == c.MAV_AUTOPILOT_INVALID  # serve: an onboard controller


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_run_through_mavproxy_tracks_as_the_direct_one(tmp_path):
    mavproxy = shutil.which("mavproxy.py")
    if mavproxy is None:
        pytest.skip("MAVProxy is not installed (pip install MAVProxy)")
    import bsrtrack as bt
    offline = [bt.simulate(bt.load_scenario("adrc-plus-circle", ON_PATH), seed=s).metrics["ed_ss"]
               for s in range(3)]
    # SITL --udpout--> MAVProxy (master) --out--> serve; serve's replies go back the same way.
    out = tmp_path / "mavproxy"
    out.mkdir()
    p_master, p_out, p_mon = free_udp_port(), free_udp_port(), free_udp_port()
    sets = [a for o in ON_PATH for a in ("--set", o)]
    common = ["adrc-plus-circle", *sets, "--time-scale", "2.0", "--overwrite"]
    serve = subprocess.Popen(
        [sys.executable, "-m", "bsrtrack", "serve", *common, "--link",
         f"udpin:127.0.0.1:{p_out}", "--log", str(out / "serve.mcap"), "--idle-stop", "5"],
        stdout=open(out / "serve.out", "w"), stderr=subprocess.STDOUT)
    proxy = subprocess.Popen(
        [mavproxy, f"--master=udpin:127.0.0.1:{p_master}", f"--out=udpout:127.0.0.1:{p_out}",
         f"--out=udpout:127.0.0.1:{p_mon}", "--daemon", "--non-interactive", "--nowait", f"--state-basedir={out}"],
        stdout=open(out / "mavproxy.out", "w"), stderr=subprocess.STDOUT, cwd=out)
    seen, stop = {}, threading.Event()

    def monitor():  # a passive ground station on MAVProxy's second --out
        from pymavlink import mavutil
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{p_mon}")
        while not stop.is_set():
            m = conn.recv_match(blocking=True, timeout=0.5)
            if m is not None and m.get_type() != "BAD_DATA":
                key = (m.get_srcSystem(), m.get_srcComponent(), m.get_type())
                seen[key] = seen.get(key, 0) + 1
                if m.get_type() == "HEARTBEAT":
                    seen[("autopilot", m.get_srcSystem(), m.get_srcComponent())] = m.autopilot
        conn.close()

    watcher = threading.Thread(target=monitor, daemon=True)
    watcher.start()
    try:
        _wait_for(out / "serve.out", "listening on", serve, 60.0)
        time.sleep(3.0)  # MAVProxy up
        sitl = subprocess.run(
            [sys.executable, "-m", "bsrtrack", "sitl", *common, "--link",
             f"udpout:127.0.0.1:{p_master}", "--log", str(out / "sitl.mcap")],
            capture_output=True, text=True, timeout=200)
        assert serve.wait(timeout=60) == 0, (out / "serve.out").read_text()
    finally:
        stop.set()
        watcher.join(timeout=5)
        for p in (serve, proxy):
            if p.poll() is None:
                p.terminate()
                p.wait(timeout=20)
    assert sitl.returncode == 0, sitl.stdout + sitl.stderr
    ed_proxy = summarize_log(out / "serve.mcap", out / "sitl.mcap")["ed_ss"]
    print(f"e_d final window: offline {[round(e * 1e3, 3) for e in offline]} mm, through "
          f"MAVProxy {ed_proxy * 1e3:.3f} mm")
    # The criterion the direct serve/SITL run meets (test_deploy_loopback).
    assert min(offline) / 1.5 <= ed_proxy <= 1.5 * max(offline)
    # The monitor sees the vehicle (the robot's heartbeat, autopilot GENERIC) and its poses.
    print("monitor saw", dict(sorted((str(k), v) for k, v in seen.items())))
    from pymavlink.dialects.v20 import common as c

    from bsrtrack.deploy.link import ROBOT_ID
    assert seen[("autopilot", *ROBOT_ID)] == c.MAV_AUTOPILOT_GENERIC
    assert seen[(*ROBOT_ID, "ATT_POS_MOCAP")] > 1000
