"""serve against the SITL on 127.0.0.1: two processes on one clock, faster than real time."""

import math

import numpy as np
import pytest

pytest.importorskip("pymavlink")
pytest.importorskip("mcap")

import bsrtrack as bt  # noqa: E402
from bsrtrack.deploy.loopback import run_loopback  # noqa: E402
from bsrtrack.deploy.mcaplog import read_log  # noqa: E402
from bsrtrack.deploy.report import replay_log, summarize_log  # noqa: E402

H = 0.02
# The circle from a point on it (40 s, final 20 s): converged well inside the run.
ON_PATH = ["simulation.duration=40", "simulation.steady_window=20",
           "initial.pose=[1.0, 0.0, 1.5707963267948966]"]


@pytest.mark.timeout(180)
def test_sitl_and_serve_track_like_simulate(tmp_path):
    offline = [bt.simulate(bt.load_scenario("adrc-plus-circle", ON_PATH), seed=s).metrics["ed_ss"]
               for s in range(3)]
    r = run_loopback("adrc-plus-circle", tmp_path, overrides=ON_PATH, time_scale=4)
    assert r["rc_sitl"] == 0 and r["rc_serve"] == 0, (tmp_path / "serve.out").read_text()
    assert r["sitl"]["status"] == "tracking"
    assert r["serve"]["stopped"] == "completed", r["serve"]
    s = summarize_log(r["serve_log"], r["sitl_log"])
    print({k: s[k] for k in ("ed_ss", "deadline_miss_rate", "compute_s", "pose_age_s")},
          s["failsafe_transitions"], r["sitl"]["link"]["on_time_rate"], offline)
    assert r["sitl"]["link"]["serve_done"]
    # The true error over the final window, against the reference serve used.
    assert s["ed_ss"] <= 1.5 * max(offline) and s["ed_ss"] >= min(offline) / 1.5
    # The SITL's own verdict scores against the same reference (serve's REF origin).
    assert r["sitl"]["metrics"]["ed_ss"] == pytest.approx(s["ed_ss"], rel=0.01)
    rep = replay_log(r["serve_log"])
    assert rep["identical"], rep["first_mismatch"]


@pytest.mark.timeout(180)
def test_failsafes_over_the_link_switch_within_a_period(tmp_path):
    sitl_args = ["--blackout", "4:5", "--invalid-at", "7", "--jump-at", "9",
                 "--heartbeat-gap", "10.5:15", "--propeller-fail", "2:18:dead"]
    r = run_loopback("adrc-plus-circle", tmp_path, overrides=["simulation.duration=20"],
                     time_scale=1, sitl_args=sitl_args)
    # 20 s is too short to converge from the paper's start: "lost" (exit 3), not diverged.
    assert r["rc_sitl"] == 3 and r["sitl"]["status"] == "lost", (tmp_path / "sitl.out").read_text()
    s = summarize_log(r["serve_log"], r["sitl_log"])
    t0 = read_log(r["serve_log"])["/bsrtrack/period"][0]["t_recv"]  # the SITL's t = 0
    # The transition each injected fault causes: (cause, earliest time after t0 [s]).
    injected = {"pose_timeout": 4.0, "pose_invalid": 7.0, "pose_jump": 9.0,
                "heartbeat_lost": 13.0}  # the last heartbeat before the gap: 10 s
    for cause, after in injected.items():
        for action in ("enter", "exit"):
            tr = next((t for t in s["failsafe_transitions"] if t["cause"] == cause
                       and t["action"] == action and t["t"] - t0 >= after - 0.1), None)
            assert tr is not None, (cause, action, s["failsafe_transitions"])
            # It reached the robot within one period of its condition (from the log's
            # timestamps: condition start to the first reply of the new state).
            assert tr["switch_latency"] is not None and tr["switch_latency"] <= H, tr
            assert tr["t"] - t0 < after + 3.0, tr
    # Every other transition (from the machine's load) is in the log too, and timed.
    assert all(t["switch_latency"] is not None for t in s["failsafe_transitions"])
    assert r["sitl"]["link"]["statustext"] >= 8  # an entry and an exit per cause
    from bsrtrack.cli import main
    assert main(["replay", r["serve_log"]]) == 0
    assert main(["log-report", r["serve_log"], "--sitl", r["sitl_log"], "--out",
                 str(tmp_path / "report")]) == 0
    assert (tmp_path / "report" / "serve-log.png").stat().st_size > 10_000
    assert "pose_jump | enter" in (tmp_path / "report" / "REPORT.md").read_text()
    assert math.isfinite(s["ed_ss"])


@pytest.mark.timeout(240)
def test_soak_short(tmp_path):
    """The soak of bench/soak.py, short: 5% loss each way, 0-20 ms jitter, two blackouts."""
    sitl_args = ["--loss", "0.05", "--jitter", "0.02", "--blackout", "8:10", "--blackout",
                 "16:17", "--fault-seed", "3"]
    r = run_loopback("adrc-plus-circle", tmp_path, overrides=["simulation.duration=24"],
                     time_scale=3, sitl_args=sitl_args)
    assert r["rc_sitl"] == 3 and r["sitl"]["status"] == "lost"  # 24 s: not converged yet
    s = summarize_log(r["serve_log"], r["sitl_log"])
    lost = r["sitl"]["link"]["packets_lost_out"] / max(r["sitl"]["link"]["poses_sent"], 1)
    assert 0.02 < lost < 0.1
    causes = [t["cause"] for t in s["failsafe_transitions"] if t["action"] == "enter"]
    assert causes.count("pose_timeout") >= 2  # at least the two blackouts
    assert s["pose_age_s"]["p50"] > 0.005  # the jitter is there
    rep = replay_log(r["serve_log"])
    assert rep["identical"], rep["first_mismatch"]


@pytest.mark.timeout(60)
def test_minimal_robot_side_example_is_answered(tmp_path):
    """examples/robot_side.py (pymavlink only, the Interface section) against serve."""
    import subprocess
    import sys
    from pathlib import Path

    from bsrtrack.deploy.loopback import free_udp_port
    port = free_udp_port()
    example = Path(__file__).resolve().parents[1] / "examples" / "robot_side.py"
    serve = subprocess.Popen([sys.executable, "-m", "bsrtrack", "serve", "paper-straight-los",
                              "--link", f"udpin:127.0.0.1:{port}", "--idle-stop", "1",
                              "--log", str(tmp_path / "ex.mcap")],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        lines = [serve.stdout.readline() for _ in range(3)]
        # It says what it does: loading (or compiling) the controller, then listening.
        assert "loading the compiled controller" in lines[0], lines
        assert "controller ready in" in lines[1] and "listening on" in lines[2], lines
        robot = subprocess.run([sys.executable, str(example), "--link",
                                f"udpout:127.0.0.1:{port}", "--seconds", "2"],
                               capture_output=True, text=True, timeout=30)
        out, _ = serve.communicate(timeout=30)
    finally:
        if serve.poll() is None:
            serve.kill()
    answered, sent = (int(w) for w in robot.stdout.split()[-8:-5:2])
    # Within its 5 ms wait: most, on this shared machine not all (the rest come later).
    assert sent >= 50 and answered >= 0.5 * sent, robot.stdout
    assert serve.returncode == 0, out
    s = summarize_log(tmp_path / "ex.mcap")
    assert s["tracking_replies"] >= 0.9 * sent


# --- nothing on the wire starves, blinds or ends it ------------------------

SHORT = ["simulation.duration=16", "simulation.steady_window=12",
         "initial.pose=[1.0, 0.0, 1.5707963267948966]"]


def _tracking(r):
    """Mean true e_d over the final window (against serve's reference) and the watchdog's
    tick gaps [s]."""
    import numpy as np
    s = summarize_log(r["serve_log"], r["sitl_log"])
    ticks = [e["t"] for e in read_log(r["serve_log"])["/bsrtrack/input"] if e["kind"] == "tick"]
    return s, np.diff(ticks)


@pytest.fixture(scope="module")
def undisturbed(tmp_path_factory):
    r = run_loopback("adrc-plus-circle", tmp_path_factory.mktemp("clean"), overrides=SHORT,
                     time_scale=2)
    assert r["rc_sitl"] in (0, 3), r  # 16 s: "lost" (not settled) is the scenario's verdict
    return _tracking(r)


class _Flood:
    """Another sender: 60 kB datagrams of valid HEARTBEATs, 20 a second."""

    def __init__(self, port):
        import os
        import socket
        import threading
        os.environ.setdefault("MAVLINK20", "1")
        from pymavlink.dialects.v20 import common
        mav = common.MAVLink(None, srcSystem=42, srcComponent=77)
        hb = mav.heartbeat_encode(12, 8, 0, 0, 4).pack(mav)
        self.data = hb * (60000 // len(hb))
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.port = port
        self.stop = threading.Event()
        self.sent = 0
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self.stop.wait(0.05):
            self.sock.sendto(self.data, ("127.0.0.1", self.port))
            self.sent += 1


@pytest.mark.timeout(180)
@pytest.mark.parametrize("fault", ["flood", "stray", "ahead", "reboot"])
def test_wire_faults_leave_tracking_and_the_watchdog(tmp_path, undisturbed, fault):
    from bsrtrack.deploy.loopback import free_udp_port
    port = free_udp_port()
    flood = None
    sitl_args = {"flood": [], "stray": ["--stray-every", "0.1", "--truncate-every", "0.7"],
                 "ahead": ["--ahead-at", "5"], "reboot": ["--clock-step", "6:-10"]}[fault]
    if fault == "flood":
        flood = _Flood(port)
        flood.thread.start()
    try:
        r = run_loopback("adrc-plus-circle", tmp_path, overrides=SHORT, time_scale=2,
                         sitl_args=sitl_args, port=port)
    finally:
        if flood is not None:
            flood.stop.set()
            flood.thread.join()
    assert r["rc_sitl"] in (0, 3), (tmp_path / "sitl.out").read_text()
    assert r["serve"]["stopped"] == "completed"
    s, gaps = _tracking(r)
    s0, g0 = undisturbed
    print(fault, s["ed_ss"], s0["ed_ss"], gaps.max(), np.percentile(gaps, 99),
          r["serve"]["dropped"], s["failsafe_transitions"])
    assert s["ed_ss"] <= 1.5 * s0["ed_ss"]
    # The watchdog ran every period as in the undisturbed run (on a loaded machine that
    # run's own ticks are some periods late: the scheduler's, not the link's).  A shared
    # 2-core machine can deschedule a process for a few hundred ms now and then; the
    # starved watchdog this guards against stopped for seconds.
    assert np.percentile(gaps, 99) <= max(1.5 * H, 2 * np.percentile(g0, 99))
    assert gaps.max() <= max(0.5, 2 * g0.max())
    if fault == "flood":
        assert flood.sent > 50 and r["serve"]["dropped"]["not_the_robot"] > 1000
    elif fault == "stray":
        link = r["sitl"]["link"]
        assert link["stray_bytes"] >= 30 and link["truncated"] >= 5
        # A stray byte costs nothing, a truncated datagram its own pose only.
        assert r["serve"]["poses"] >= r["sitl"]["link"]["poses_sent"] - link["truncated"] - 2
    elif fault == "ahead":
        assert r["serve"]["ahead"] == 1 and r["sitl"]["link"]["serve_done"]
    else:  # the robot's clock stepped back 10 s: a short pose_timeout, then relocated
        assert r["serve"]["relocations"] == 1 and r["sitl"]["link"]["serve_done"]
        entries = [t for t in s["failsafe_transitions"] if t["action"] == "enter"]
        assert any(t["cause"] == "pose_timeout" for t in entries)


# --- failsafes that cost less than the fault -------------------------------

RECOVER = ["simulation.duration=41", "simulation.steady_window=20",
           "initial.pose=[1.0, 0.0, 1.5707963267948966]"]
OUTAGES = {"blackout": (["--blackout", "25:25.5"], "pose_timeout"),
           "heartbeat_gap": (["--heartbeat-gap", "25:30"], "heartbeat_lost")}


def _after_recovery(r, cause, clean=None):
    """``(max e_d, mean e_d, drift)`` [m] over the 10 s of reference after the recovery from
    ``cause``: the true error (SITL state against serve's reference, by stamp); the drift is
    the error at the first tracked reply minus the undisturbed run's at that reference time."""
    from bsrtrack.deploy.report import _true_errors
    serve, sitl = read_log(r["serve_log"]), read_log(r["sitl_log"])
    tracked = [p for p in serve["/bsrtrack/period"] if p["tracking"]]
    eds = _true_errors(tracked, sitl["/sitl/period"])
    if cause is None:
        return eds
    exit_t = max(e["t"] for e in serve["/bsrtrack/event"] if e["cause"] == cause
                 and e["action"] == "exit")
    t0, e0, _ = next(x for x in eds if x[2] >= exit_t)
    win = [e for t, e, _ in eds if t0 <= t < t0 + 10.0]
    ref = {round(t / H): e for t, e, _ in clean}
    base = [ref[round(t / H)] for t, _, _ in eds if t0 <= t < t0 + 10.0 and round(t / H) in ref]
    # The undisturbed run's error at the nearest reference time it answered (a loaded
    # machine may have skipped that very period).
    k0 = min(ref, key=lambda k: abs(k - round(t0 / H)))
    return max(win), float(np.mean(win)), e0 - ref[k0], max(base)


@pytest.fixture(scope="module")
def undisturbed_long(tmp_path_factory):
    r = run_loopback("adrc-plus-circle", tmp_path_factory.mktemp("clean40"), overrides=RECOVER,
                     time_scale=4)
    return _after_recovery(r, None)


@pytest.mark.timeout(180)
@pytest.mark.parametrize("outage", list(OUTAGES))
def test_recovery_costs_no_more_than_the_outage_drift(tmp_path, undisturbed_long, outage):
    """Resumed on the pose clock (the default), the 10 s after a 0.5 s blackout or a 5 s
    heartbeat gap track within 1.5x the undisturbed run plus the outage's own drift."""
    args, cause = OUTAGES[outage]
    r = run_loopback("adrc-plus-circle", tmp_path, overrides=RECOVER, time_scale=4,
                     sitl_args=args)
    worst, mean, drift, base = _after_recovery(r, cause, undisturbed_long)
    print(outage, {"max": worst, "mean": mean, "drift": drift, "undisturbed_max": base})
    assert worst <= 1.5 * base + max(drift, 0.0)
