"""The real-time deployment: MAVLink conventions, failsafe states, MCAP logs, replay, SITL."""

import json
import math

import numpy as np
import pytest

pytest.importorskip("pymavlink")
pytest.importorskip("mcap")

import bsrtrack as bt  # noqa: E402
from bsrtrack.deploy.failsafe import CAUSES, FailsafeConfig, Supervisor  # noqa: E402
from bsrtrack.deploy.link import (  # noqa: E402
    parse_link,
    quaternion_from_yaw,
    yaw_from_quaternion,
)
from bsrtrack.errors import ConfigError  # noqa: E402

H = 0.02
US = 20000  # one period in microseconds


@pytest.fixture(scope="module")
def scenario():
    return bt.load_scenario("adrc-plus-circle")


def _poses(sc, n, k0=0):
    """Stamps and poses of a robot resting at the scenario's initial pose."""
    x, y, psi = sc.initial.pose
    return [((k0 + k) * US, (x, y, psi)) for k in range(n)]


def _feed(sup, stream, t0=0.0):
    replies = []
    for stamp, pose in stream:
        t = t0 + stamp * 1e-6
        replies.append(sup.pose(t, stamp, pose))
        sup.sent(t, t + 1e-4)
        sup.tick(t)
    return replies


# --- conventions -----------------------------------------------------------

def test_yaw_quaternion_hand_values():
    # A yaw of pi/4 is the rotation by pi/4 about z: q = [cos(pi/8), 0, 0, sin(pi/8)].
    q = quaternion_from_yaw(math.pi / 4)
    assert q == pytest.approx([0.9238795325, 0.0, 0.0, 0.3826834324], abs=1e-10)
    assert yaw_from_quaternion([0.9238795325112867, 0, 0, 0.3826834323650898]) == pytest.approx(
        math.pi / 4, abs=1e-12)
    # 90 degrees about z.
    assert yaw_from_quaternion([math.sqrt(0.5), 0, 0, math.sqrt(0.5)]) == pytest.approx(math.pi / 2)
    for psi in (-3.1, -1.0, 0.0, 0.5, 3.1):
        assert yaw_from_quaternion(quaternion_from_yaw(psi)) == pytest.approx(psi, abs=1e-12)


def test_link_urls():
    assert parse_link("udpin:0.0.0.0:14550") == ("udpin:0.0.0.0:14550", 115200)
    assert parse_link("udpout:127.0.0.1:14550")[0] == "udpout:127.0.0.1:14550"
    assert parse_link("/dev/ttyUSB0:57600") == ("/dev/ttyUSB0", 57600)
    assert parse_link("/dev/ttyACM0") == ("/dev/ttyACM0", 115200)
    with pytest.raises(ConfigError, match="is not a link; use udpin:HOST:PORT"):
        parse_link("http://robot")
    with pytest.raises(ConfigError, match="needs HOST:PORT after the scheme"):
        parse_link("udpin:14550")


def test_mavlink_roundtrip_of_pose_and_forces():
    from pymavlink.dialects.v20 import common

    from bsrtrack.deploy.link import forces_from_message, pose_from_message, send_forces, send_pose
    mav = common.MAVLink(None, srcSystem=1, srcComponent=1)

    class Conn:
        pass
    conn = Conn()
    conn.mav = mav
    buf = send_pose(conn, 123456, (1.25, -2.5, 0.75), send=False)
    msg = common.MAVLink(None).parse_char(buf)
    stamp, pose = pose_from_message(msg)
    assert stamp == 123456
    assert pose == pytest.approx((1.25, -2.5, 0.75), abs=1e-6)  # float32 quaternion
    buf = send_pose(conn, 7, (1.0, 2.0, -0.5), kind="VISION_POSITION_ESTIMATE", send=False)
    assert pose_from_message(common.MAVLink(None).parse_char(buf)) == (7, (1.0, 2.0, -0.5))
    buf = send_forces(conn, 99, [0.5, 1.0, 1.5, 2.0], f_max=2.0, send=False)
    msg = common.MAVLink(None).parse_char(buf)
    assert list(msg.controls) == [0.25, 0.5, 0.75, 1.0, 0, 0, 0, 0]
    assert forces_from_message(msg, 2.0) == (99, [0.5, 1.0, 1.5, 2.0])


# --- failsafe states -------------------------------------------------------

def test_config_validation():
    with pytest.raises(ConfigError, match="FailsafeConfig.safe_output must be one of"):
        FailsafeConfig(safe_output="zero")
    with pytest.raises(ConfigError, match="FailsafeConfig.recover_poses must be an integer >= 1"):
        FailsafeConfig(recover_poses=0)


def test_reference_starts_at_first_pose_and_tracks(scenario):
    sup = Supervisor(scenario)
    replies = _feed(sup, _poses(scenario, 5, k0=1000))
    assert [r.t_ref for r in replies] == pytest.approx([0.0, 0.02, 0.04, 0.06, 0.08])
    assert all(r.tracking for r in replies) and sup.mode == "tracking"
    # The same forces as the controller stepped directly with the same reference.
    ctrl = scenario.controller.make(scenario.thrusters, H, scenario.nominal_model)
    pose = scenario.initial.pose
    for r in replies:
        ref = scenario.trajectory.table(np.array([r.t_ref]))[0]
        if r is replies[0]:
            ctrl.reset(pose, ref)
        assert np.array_equal(ctrl.step(r.t_ref, pose, ref), r.forces)


def _check_transition(sup, cause, action, t):
    tr = [x for x in sup.transitions if x.cause == cause and x.action == action]
    assert tr, f"no {action} of {cause}: {sup.transitions}"
    assert tr[0].t == pytest.approx(t)
    assert tr[0].text == f"FAILSAFE {action.upper()} {cause}"


def _assert_bumpless(sup, scenario, reply, pose):
    """The first reply after recovery is a controller freshly reset at that pose."""
    ctrl = scenario.controller.make(scenario.thrusters, H, scenario.nominal_model)
    ref = scenario.trajectory.table(np.array([reply.t_ref]))[0]
    ctrl.reset(pose, ref)
    assert np.array_equal(ctrl.step(reply.t_ref, pose, ref), reply.forces)


def test_pose_timeout_enters_at_expiry_and_recovers_with_held_reference(scenario):
    sup = Supervisor(scenario, FailsafeConfig(on_recovery="hold"))
    _feed(sup, _poses(scenario, 10))
    last = 9 * H
    assert sup.expiry() == pytest.approx(last + 3 * H)
    assert sup.tick(last + 3 * H) is None  # not yet: exactly 3 periods
    safe = sup.tick(last + 3 * H + 1e-6)
    assert safe is not None and not safe.tracking
    assert np.array_equal(safe.forces, np.full(4, scenario.thrusters.f_static))
    _check_transition(sup, "pose_timeout", "enter", last + 3 * H + 1e-6)
    assert sup.transitions[0].since == pytest.approx(last + 3 * H)
    # One safe message per period while nothing comes.
    assert sup.tick(last + 3.5 * H) is None and sup.tick(last + 4.1 * H) is not None
    sup.transitions.clear()
    back = _feed(sup, _poses(scenario, 2, k0=50))
    assert not back[0].tracking and back[1].tracking
    _check_transition(sup, "pose_timeout", "exit", 51 * H)
    assert back[1].t_ref == pytest.approx(10 * H)  # held: resumes one period after the last
    _assert_bumpless(sup, scenario, back[1], scenario.initial.pose)


def test_resume_keeps_the_reference_clock(scenario):
    assert FailsafeConfig().on_recovery == "resume"  # the default
    sup = Supervisor(scenario)
    _feed(sup, _poses(scenario, 10))
    sup.tick(1.0)
    back = _feed(sup, _poses(scenario, 2, k0=60))
    assert back[1].t_ref == pytest.approx(61 * H)


@pytest.mark.parametrize("bad", [(math.nan, 0.0, 0.0), (0.0, math.inf, 0.0), (500.0, 0.0, 0.0),
                                 (0.0, 0.0, 7.0)])
def test_invalid_pose_switches_at_once(scenario, bad):
    sup = Supervisor(scenario, FailsafeConfig(safe_output="off"))
    _feed(sup, _poses(scenario, 5))
    r = sup.pose(5 * H, 5 * US, bad)
    assert not r.tracking and np.array_equal(r.forces, np.zeros(4))
    _check_transition(sup, "pose_invalid", "enter", 5 * H)
    back = _feed(sup, _poses(scenario, 2, k0=6))
    assert [b.tracking for b in back] == [False, True]
    _check_transition(sup, "pose_invalid", "exit", 7 * H)
    _assert_bumpless(sup, scenario, back[1], scenario.initial.pose)


def test_pose_jump(scenario):
    sup = Supervisor(scenario)
    _feed(sup, _poses(scenario, 5))
    x, y, psi = scenario.initial.pose
    # 1 m/s for 20 ms plus the 5 cm margin: 7 cm is allowed, 8 cm is not.
    assert sup.pose(5 * H, 5 * US, (x + 0.069, y, psi)).tracking
    r = sup.pose(6 * H, 6 * US, (x + 0.069 + 0.08, y, psi))
    assert not r.tracking
    _check_transition(sup, "pose_jump", "enter", 6 * H)
    # Back where it was: a jump again; then two consistent poses end it.
    back = _feed(sup, [(k * US, (x, y, psi)) for k in (7, 8, 9)])
    assert [b.tracking for b in back] == [False, False, True]
    _check_transition(sup, "pose_jump", "exit", 9 * H)


def test_heartbeat_lost(scenario):
    sup = Supervisor(scenario)
    assert sup.tick(100.0) is None  # not armed before the first heartbeat
    sup.heartbeat(0.0)
    assert sup.expiry() == pytest.approx(3.0)
    assert sup.tick(3.0) is None and not sup.active  # exactly 3 s: not yet
    safe = sup.tick(3.0 + 1e-6)
    assert safe is not None and not safe.tracking
    _check_transition(sup, "heartbeat_lost", "enter", 3.0 + 1e-6)
    assert sup.transitions[0].since == pytest.approx(3.0)
    sup.heartbeat(3.01)
    _check_transition(sup, "heartbeat_lost", "exit", 3.01)
    assert sup.mode == "waiting"


class _Failing:
    """A controller that raises at its n-th step."""

    def __init__(self, inner, fail_at):
        self.inner, self.fail_at, self.n, self.resets = inner, fail_at, 0, 0

    def reset(self, pose, ref):
        self.resets += 1
        self.inner.reset(pose, ref)

    def step(self, t, pose, ref):
        self.n += 1
        if self.n == self.fail_at:
            raise ValueError("pose must be finite")
        return self.inner.step(t, pose, ref)


def test_controller_error(scenario):
    inner = scenario.controller.make(scenario.thrusters, H, scenario.nominal_model)
    ctrl = _Failing(inner, fail_at=4)
    sup = Supervisor(scenario, controller=ctrl)
    replies = _feed(sup, _poses(scenario, 8))
    assert [r.tracking for r in replies] == [True, True, True, False, False, True, True, True]
    _check_transition(sup, "controller_error", "enter", 3 * H)
    assert "ValueError: pose must be finite" in sup.transitions[0].detail
    _check_transition(sup, "controller_error", "exit", 5 * H)
    assert ctrl.resets == 2  # at the start and at the recovery


def test_deadline_overrun(scenario):
    """Late replies are counted only; compute over the deadline in a row is advisory:
    reported, but the controller keeps tracking with its state (no safe output, no reset)."""
    cfg = FailsafeConfig(overrun_limit=2)
    sup, ref = Supervisor(scenario, cfg), Supervisor(scenario, cfg)
    _feed(sup, _poses(scenario, 3))
    _feed(ref, _poses(scenario, 3))
    late = 0.25 * H + 1e-4
    pose = scenario.initial.pose
    for k in (3, 4, 5):  # sent late (the loop waited), computed in time
        a, b = sup.pose(k * H, k * US, pose), ref.pose(k * H, k * US, pose)
        sup.sent(k * H, k * H + late, cpu=1e-4)
        ref.sent(k * H, k * H + 1e-4)
        assert a.tracking and np.array_equal(a.forces, b.forces)
    assert sup.counts["late"] == 3 and not sup.active and not sup.transitions
    for k in (6, 7):  # the controller's own compute over the deadline, twice in a row
        a, b = sup.pose(k * H, k * US, pose), ref.pose(k * H, k * US, pose)
        sup.sent(k * H, k * H + late, cpu=late)
        ref.sent(k * H, k * H + 1e-4)
        assert a.tracking and np.array_equal(a.forces, b.forces)
    _check_transition(sup, "deadline_overrun", "enter", 7 * H + late)
    assert sup.mode == "tracking" and sup.tick(7 * H + late) is None and not sup.safe_due
    r = sup.pose(8 * H, 8 * US, pose)
    assert r.tracking and r.active == ("deadline_overrun",)
    assert np.array_equal(r.forces, ref.pose(8 * H, 8 * US, pose).forces)  # no reset
    sup.sent(8 * H, 8 * H + 1e-4)
    _check_transition(sup, "deadline_overrun", "exit", 8 * H + 1e-4)
    assert sup.counts["overruns"] == 2 and sup.counts["late"] == 5


def test_stamp_far_ahead_is_refused_and_costs_nothing(scenario):
    sup, ref = Supervisor(scenario), Supervisor(scenario)
    _feed(sup, _poses(scenario, 5))
    _feed(ref, _poses(scenario, 5))
    pose = scenario.initial.pose
    assert sup.pose(5 * H, 5 * US + 3600 * 10**6, pose) is None  # one hour ahead
    assert sup.counts["ahead"] == 1 and sup.mode == "tracking" and not sup.transitions
    a = _feed(sup, _poses(scenario, 5, k0=5))
    b = _feed(ref, _poses(scenario, 5, k0=5))
    assert all(x.tracking and np.array_equal(x.forces, y.forces) for x, y in zip(a, b, strict=True))
    # Within stamp_ahead (0.5 s) of the receive clock: accepted as the clock's jitter.
    assert sup.pose(10 * H, 10 * US + 400_000, pose) is not None and sup.counts["ahead"] == 1


@pytest.mark.parametrize("step", [-10.0, -1000.0, 5.0])
def test_a_robot_clock_that_steps_relocates_the_time_base(scenario, step):
    """A reboot (stamps back) or a clock set forward: a pose timeout, then the mission goes
    on with the reference where the receive clock says, not at its end nor stuck."""
    sup = Supervisor(scenario)
    _feed(sup, _poses(scenario, 50, k0=10**6))
    dk = int(round(step / H))
    back = []
    for i, (stamp, pose) in enumerate(_poses(scenario, 10, k0=10**6 + 50 + dk)):
        t = (10**6 + 50 + i) * H  # the receive clock goes on
        back.append(sup.pose(t, stamp, pose))
        sup.sent(t, t + 1e-4)
        sup.tick(t)
    assert [b is not None and b.tracking for b in back[:3]] == [False] * 3  # refused
    assert sup.counts["relocations"] == 1 and sup.notes
    _check_transition(sup, "pose_timeout", "enter", (10**6 + 53) * H)
    assert back[-1].tracking and sup.mode == "tracking"
    # On the old time base: poses 50..59 at the receive clock are t_ref 1.0..1.18 s.
    assert back[-1].t_ref == pytest.approx(59 * H, abs=1e-6)


def test_zero_quaternion_is_an_invalid_pose(scenario):
    from pymavlink.dialects.v20 import common

    from bsrtrack.deploy.link import pose_from_message
    mav = common.MAVLink(None)
    msg = mav.att_pos_mocap_encode(1, [0.0, 0.0, 0.0, 0.0], 1.0, 2.0, 0.0)
    _, pose = pose_from_message(msg)
    assert math.isnan(pose[2])
    sup = Supervisor(scenario)
    _feed(sup, _poses(scenario, 3))
    assert not sup.pose(3 * H, 3 * US, pose).tracking
    _check_transition(sup, "pose_invalid", "enter", 3 * H)
    msg = mav.att_pos_mocap_encode(1, [0.0, 0.0, 0.0, 2.0], 1.0, 2.0, 0.0)  # not a rotation
    assert math.isnan(pose_from_message(msg)[1][2])


def test_nmpc_runs_compiled_and_is_refused_with_casadi():
    """As docs/deploy.md says: the compiled NMPC (solver = "rti") runs, the CasADi ones
    (ipopt, sqp-rti) are refused in one line."""
    sc = bt.load_scenario("tuned-nmpc")
    assert sc.controller.solver == "rti"
    sup = Supervisor(sc)
    replies = _feed(sup, _poses(sc, 5))
    assert all(r.tracking and np.isfinite(r.forces).all() for r in replies)
    with pytest.raises(ConfigError, match="serve needs a compiled controller .* with solver = "
                                          "'ipopt'"):
        Supervisor(bt.load_scenario("tuned-nmpc", ['controller.solver="ipopt"']))


def test_stale_pose_is_ignored_and_duration_ends(scenario):
    sc = bt.load_scenario("adrc-plus-circle", ["simulation.duration=0.1"])
    sup = Supervisor(sc)
    _feed(sup, _poses(sc, 3))
    assert sup.pose(0.1, 1 * US, sc.initial.pose) is None and sup.counts["stale"] == 1
    replies = _feed(sup, [(k * US, sc.initial.pose) for k in (3, 4, 5)])
    assert [r.tracking for r in replies[:2]] == [True, True]
    assert not replies[2].tracking and sup.mode == "done"


def test_every_cause_has_a_test():
    names = {n for n in globals() if n.startswith("test_")}
    for cause in CAUSES:
        key = cause.split("_")[0] if cause != "pose_timeout" else "pose_timeout"
        assert any(key in n for n in names), cause


# --- logs and replay -------------------------------------------------------

def _tiny_log(tmp_path, scenario):
    """A serve-format log written from a supervisor fed by hand."""
    from bsrtrack.deploy.mcaplog import LogWriter
    from bsrtrack.deploy.serve import SERVE_TOPICS
    path = tmp_path / "tiny.mcap"
    cfg = FailsafeConfig()
    sup = Supervisor(scenario, cfg)
    w = LogWriter(path, SERVE_TOPICS)
    w.write("/bsrtrack/meta", {"kind": "serve", "version": "x", "scenario": scenario.to_dict(),
                               "config": cfg.to_dict(),
                               "options": {"link": "none", "start_on_command": False,
                                           "time_scale": 1.0, "period": H}})
    seq = 0
    stream = _poses(scenario, 20) + [(20 * US, (math.nan, 0.0, 0.0))] + _poses(scenario, 5, 21)
    for stamp, pose in stream:
        t = stamp * 1e-6
        seq += 1
        w.write("/bsrtrack/input", {"seq": seq, "kind": "pose", "t": t, "stamp_us": stamp,
                                    "pose": list(pose)})
        r = sup.pose(t, stamp, pose)
        w.write("/bsrtrack/period", {"seq": seq, "stamp_us": stamp, "t_recv": t,
                                     "t_sent": t + 1e-4, "compute": 1e-4, "age": 0.0,
                                     "late": False, "mode": r.mode, "failsafe": list(r.active),
                                     "tracking": r.tracking, "t_ref": r.t_ref,
                                     "reference": r.reference if r.reference is not None
                                     else [], "pose": list(pose), "forces": r.forces,
                                     "controls": r.forces / 2.0, "internals": r.internals})
        seq += 1
        w.write("/bsrtrack/input", {"seq": seq, "kind": "sent", "t": t + 1e-4, "t_recv": t,
                                    "t_sent": t + 1e-4})
        sup.sent(t, t + 1e-4)
        for tr in sup.transitions:
            w.write("/bsrtrack/event", {"t": tr.t, "cause": tr.cause, "action": tr.action,
                                        "since": tr.since, "detail": tr.detail,
                                        "text": tr.text})
        sup.transitions.clear()
    w.close()
    return path


def test_log_opens_with_mcap_reader_and_replays(tmp_path, scenario):
    from mcap.reader import make_reader

    from bsrtrack.deploy.report import replay_log
    path = _tiny_log(tmp_path, scenario)
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        topics = {c.topic for c in summary.channels.values()}
        assert topics == {"/bsrtrack/meta", "/bsrtrack/input", "/bsrtrack/period",
                          "/bsrtrack/event", "/bsrtrack/link", "/foxglove/pose",
                          "/foxglove/scene", "/foxglove/log"}
        assert {s.encoding for s in summary.schemas.values()} == {"jsonschema"}
        msgs = list(reader.iter_messages(topics=["/bsrtrack/input"]))
        nan_pose = [json.loads(m.data) for _, _, m in msgs if b'"nonfinite"' in m.data]
        assert nan_pose and nan_pose[0]["pose"][0] is None
        assert nan_pose[0]["nonfinite"] == ["/pose/0=NaN"]
    r = replay_log(path)
    assert r["identical"], r["first_mismatch"]
    assert r["replies"] == 26 and r["transitions"] == 2


def test_replay_detects_a_changed_force(tmp_path, scenario):
    from bsrtrack.deploy.mcaplog import LogWriter, read_log
    from bsrtrack.deploy.report import replay_log
    from bsrtrack.deploy.serve import SERVE_TOPICS
    topics = read_log(_tiny_log(tmp_path, scenario))
    topics["/bsrtrack/period"][7]["forces"][2] = np.nextafter(
        topics["/bsrtrack/period"][7]["forces"][2], 3.0)  # one ulp
    path = tmp_path / "changed.mcap"
    w = LogWriter(path, SERVE_TOPICS)
    for topic, msgs in topics.items():
        for m in msgs:
            w.write(topic, m)
    w.close()
    r = replay_log(path)
    assert not r["identical"] and "forces" in r["first_mismatch"]


def test_log_writer_refuses_to_overwrite(tmp_path):
    from bsrtrack.deploy.mcaplog import LogWriter
    from bsrtrack.errors import BsrtrackError
    (tmp_path / "a.mcap").write_bytes(b"x")
    with pytest.raises(BsrtrackError, match="exists; pass --overwrite"):
        LogWriter(tmp_path / "a.mcap", ["/bsrtrack/meta"])


def test_cli_user_errors(capsys):
    from bsrtrack.cli import main
    assert main(["serve", "paper-circle", "--link", "http://x"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is not a link" in err
    assert main(["serve", "paper-circle", "--link", "udpin:127.0.0.1:1", "--failsafe",
                 "bogus=1"]) == 2
    assert "unknown key failsafe.bogus; valid keys of failsafe: deadline," in \
        capsys.readouterr().err
    assert main(["sitl", "paper-circle", "--link", "udpout:127.0.0.1:1", "--blackout",
                 "5"]) == 2
    assert "START:END" in capsys.readouterr().err


def test_start_on_command_and_at_a_time(scenario):
    sup = Supervisor(scenario, start_on_command=True)
    replies = _feed(sup, _poses(scenario, 3))
    assert not any(r.tracking for r in replies) and sup.mode == "waiting"
    sup.start(0.05)
    r = sup.pose(3 * H, 3 * US, scenario.initial.pose)
    assert r.tracking and r.t_ref == 0.0
    sup = Supervisor(scenario, start_at=0.05)
    replies = _feed(sup, _poses(scenario, 5))
    assert [r.tracking for r in replies] == [False, False, False, True, True]
    assert replies[3].t_ref == 0.0


def test_lost_poses_step_the_controller_on_the_last_pose(scenario):
    """Two poses lost: the next one steps the controller for them on the last pose first,
    as ``simulate``'s camera does on a dropout."""
    sup = Supervisor(scenario)
    x, y, psi = scenario.initial.pose
    moved = [(k * US, (x + 0.001 * k, y, psi)) for k in range(10)]
    got = _feed(sup, moved[:5] + moved[7:])
    ctrl = scenario.controller.make(scenario.thrusters, H, scenario.nominal_model)
    want = []
    for k in range(10):
        pose = moved[min(k, 4) if k in (5, 6) else k][1]
        ref = scenario.trajectory.table(np.array([k * H]))[0]
        if k == 0:
            ctrl.reset(pose, ref)
        want.append(ctrl.step(k * H, pose, ref))
    assert len(got) == 8 and sup.counts["held_steps"] == 2
    for r, w in zip(got, want[:5] + want[7:], strict=True):
        assert np.array_equal(r.forces, w)


def test_recovery_seeds_the_observer_rates_with_the_robots_velocity(scenario):
    """Bumpless on a moving robot: after a blackout the ESO rates start at the velocity
    fitted to the recent poses (here exactly 0.1 m/s north, 0.05 m/s east, 0.02 rad/s)."""
    from bsrtrack.kernels.tracking import SX, SY, SYAW, Z2
    sup = Supervisor(scenario)
    x0, y0, psi0 = scenario.initial.pose

    def at(k):
        t = k * H
        return k * US, (x0 + 0.1 * t, y0 + 0.05 * t, psi0 + 0.02 * t)
    _feed(sup, [at(k) for k in range(20)])
    sup.tick(19 * H + 3 * H + 1e-6)  # blackout: pose_timeout
    assert sup.mode == "failsafe"
    back = _feed(sup, [at(k) for k in (40, 41)])
    assert back[1].tracking
    assert sup.velocity() == pytest.approx((0.1, 0.05, 0.02), abs=1e-9)
    # After the first step the ESOs have made one correction from there; unseeded
    # they would start from 0.
    st = sup.controller.state
    assert st[SX + Z2] == pytest.approx(0.1, abs=0.01)
    assert st[SY + Z2] == pytest.approx(0.05, abs=0.01)
    assert st[SYAW + Z2] == pytest.approx(0.02, abs=0.005)


# --- smaller cuts ----------------------------------------------------------

def test_huge_finite_heading_is_refused_like_nan(scenario):
    from bsrtrack.errors import InputError
    ctrl = scenario.controller.make(scenario.thrusters, H, scenario.nominal_model)
    twin = scenario.controller.make(scenario.thrusters, H, scenario.nominal_model)
    pose = scenario.initial.pose
    ref = scenario.trajectory.table(np.array([0.0]))[0]
    for c in (ctrl, twin):
        c.reset(pose, ref)
        c.step(0.0, pose, ref)
    for psi in (1e12, -1e300, 2e6):
        with pytest.raises(InputError, match="heading must be within"):
            ctrl.step(H, (pose[0], pose[1], psi), ref)
    # Nothing changed: the next good sample gives what a controller never shown them gives.
    assert np.array_equal(ctrl.step(H, pose, ref), twin.step(H, pose, ref))
    # serve: an invalid pose (its |psi| > 2 pi), the safe output, never a crash.
    sup = Supervisor(scenario)
    _feed(sup, _poses(scenario, 3))
    assert not sup.pose(3 * H, 3 * US, (pose[0], pose[1], 1e12)).tracking


def test_output_paths_are_checked_before_the_mission(tmp_path, capsys):
    import time

    from bsrtrack.cli import main
    (tmp_path / "f.txt").write_text("x")
    cases = [["--summary", str(tmp_path / "f.txt" / "x.json")],
             ["--log", str(tmp_path / "f.txt" / "x.mcap")],
             ["--log", "/proc/bsrtrack-x.mcap"],
             ["--summary", str(tmp_path)]]
    for extra in cases:
        t = time.monotonic()
        assert main(["serve", "paper-circle", "--link", "udpin:127.0.0.1:1", *extra]) == 2
        assert time.monotonic() - t < 5  # refused at once, not after the mission
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("bsrtrack: error: --"), err
    assert main(["sitl", "paper-circle", "--link", "udpout:127.0.0.1:1", "--summary",
                 str(tmp_path / "f.txt" / "x.json")]) == 2
    assert "cannot write in" in capsys.readouterr().err


def test_serial_link_opens_with_pyserial(capsys):
    pytest.importorskip("serial")
    from bsrtrack.cli import main
    assert main(["serve", "paper-straight-los", "--link", "/dev/ttyBSRTRACK9:57600"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot open link '/dev/ttyBSRTRACK9:57600'" in err, err
    assert "ModuleNotFoundError" not in err


def test_reply_statistics_take_fixed_memory_and_are_within_a_percent():
    from bsrtrack.deploy.report import percentiles
    from bsrtrack.deploy.serve import Quantiles
    rng = np.random.default_rng(1)
    values = rng.lognormal(-7, 0.6, 200_000)
    q = Quantiles()
    size = q.counts.nbytes
    for v in values:
        q.add(float(v))
    exact, got = percentiles(values), q.summary()
    assert q.counts.nbytes == size and got["n"] == exact["n"] and got["max"] == exact["max"]
    for k in ("p50", "p95", "p99"):
        assert got[k] == pytest.approx(exact[k], rel=0.01)


def test_the_supervisor_holds_no_per_reply_memory(scenario):
    import tracemalloc
    sup = Supervisor(scenario)
    x, y, psi = scenario.initial.pose

    def run(k0, n):
        for k in range(k0, k0 + n):
            t = k * H
            sup.pose(t, k * US, (x, y, psi))
            sup.sent(t, t + 1e-4)
            sup.tick(t)
            sup.transitions.clear()
    sc = bt.load_scenario("adrc-plus-circle", ["simulation.duration=100000"])
    sup = Supervisor(sc)
    run(0, 2000)
    tracemalloc.start()
    run(2000, 2000)
    a = tracemalloc.get_traced_memory()[0]
    run(4000, 20000)
    b = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    assert b - a < 20_000, b - a  # 20,000 more replies: no growth


def test_warm_up_command(capsys):
    from bsrtrack.cli import main
    assert main(["warm-up", "paper-straight-los"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("warm-up: paper-straight-los (ADRCConfig) ready in"), out


@pytest.mark.slow
def test_warm_up_fills_an_empty_cache(tmp_path):
    """With an empty numba cache, warm-up compiles; serve then loads in seconds."""
    import os
    import subprocess
    import sys
    import time
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path)}
    run = subprocess.run([sys.executable, "-m", "bsrtrack", "warm-up", "paper-straight-los"],
                         env=env, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    assert list(tmp_path.rglob("*.nbi"))
    t = time.monotonic()
    again = subprocess.run([sys.executable, "-m", "bsrtrack", "warm-up", "paper-straight-los"],
                           env=env, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0 and time.monotonic() - t < 20


def test_log_times_are_monotonic_anchored_to_the_wall_clock(tmp_path, monkeypatch):
    import time

    from mcap.reader import make_reader

    from bsrtrack.deploy.mcaplog import LogWriter
    w = LogWriter(tmp_path / "t.mcap", ["/bsrtrack/event"])
    wall0 = w.wall_start_ns
    real = time.time_ns
    monkeypatch.setattr(time, "time_ns", lambda: real() - 3600 * 10**9)  # NTP steps back 1 h
    for k in range(3):
        w.write("/bsrtrack/event", {"t": k, "cause": "c", "action": "enter", "since": 0,
                                    "detail": "", "text": ""})
    w.close()
    with open(tmp_path / "t.mcap", "rb") as fh:
        times = [m.log_time for _, _, m in make_reader(fh).iter_messages(log_time_order=False)]
    assert times == sorted(times) and wall0 <= times[0] < wall0 + 10**9
