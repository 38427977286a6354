"""Subcommands ``serve``, ``sitl``, ``log-report``, ``replay``, ``keygen`` and ``warm-up``
(registered by ``bsrtrack.cli``)."""

import json
import sys

from ..errors import BsrtrackError
from ..status import StopReason, exit_code

__all__ = ["add_commands"]


def _print(text):
    print(text, flush=True)


def _interval(text):
    try:
        a, b = (float(v) for v in text.split(":"))
    except ValueError:
        raise BsrtrackError(f"interval {text!r} must be START:END in seconds, e.g. 60:65") from None
    return (a, b)


def _failsafe_config(args):
    """``--failsafe KEY=VALUE`` options as a `FailsafeConfig`, read like a scenario's table
    (`bsrtrack.config.build`: the same one-line error for a wrong key or type)."""
    from ..config import build, parse_assignments
    from .failsafe import FailsafeConfig
    return build(FailsafeConfig, parse_assignments(args.failsafe, "--failsafe"), "failsafe")


def _check_output(path, option):
    """Refuse, before the mission, an output path that could not be written at its end."""
    if not path:
        return
    import tempfile
    from pathlib import Path
    p = Path(path)
    if p.is_dir():
        raise BsrtrackError(f"{option} {path} is a folder; give a file name")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=p.parent, prefix=f".{p.name}.", suffix=".probe"):
            pass
    except OSError as exc:
        raise BsrtrackError(f"{option} {path}: cannot write in {p.parent} "
                            f"({exc.strerror or exc})") from None


def _key(args):
    if not getattr(args, "key", None):
        return None
    from .link import read_key
    return read_key(args.key)


def _ident(text, option):
    from .link import parse_ident
    return parse_ident(text, option)


def _write_json(path, obj):
    if path:
        from ..io import atomic_write_json
        atomic_write_json(path, obj)


def cmd_serve(args):
    from ..scenario import load_scenario
    from .link import GROUND_ID, parse_link
    from .serve import serve
    scenario = load_scenario(args.scenario, args.set)
    parse_link(args.link)
    _check_output(args.summary, "--summary")
    _check_output(args.log, "--log")
    if args.log and not args.overwrite:
        from pathlib import Path
        if Path(args.log).exists():
            raise BsrtrackError(f"log {args.log} exists; pass --overwrite or choose another --log")
    config = _failsafe_config(args)
    from .failsafe import Supervisor
    Supervisor(scenario, config)  # refuses a controller serve cannot run, before anything else
    ground = [_ident(g, "--ground-id") for g in args.ground_id] or [GROUND_ID]
    summary = serve(scenario, args.link, log=args.log, config=config,
                    start_on_command=args.start_on_command, start_after=args.start_after,
                    time_scale=args.time_scale,
                    idle_stop=args.idle_stop, progress=_print, overwrite=args.overwrite,
                    robot_id=_ident(args.robot_id, "--robot-id"), ground_ids=ground,
                    key=_key(args), link_id=args.link_id, foxglove=args.foxglove)
    _write_json(args.summary, summary)
    return 0 if StopReason(summary["stopped"]).ok else 1


def cmd_sitl(args):
    from ..scenario import load_scenario
    from .sitl import Faults, run_sitl
    overrides = list(args.set)
    if args.propeller_fail:
        parts = args.propeller_fail.split(":")
        if len(parts) not in (2, 3):
            raise BsrtrackError(f"--propeller-fail {args.propeller_fail!r} must be INDEX:TIME or "
                                "INDEX:TIME:dead|stuck, e.g. 2:60:dead")
        overrides += [f"propellers.fail_index={parts[0]}", f"propellers.fail_time={parts[1]}"]
        if len(parts) == 3:
            overrides.append(f'propellers.fail_mode="{parts[2]}"')
    scenario = load_scenario(args.scenario, overrides)
    step = {}
    if args.clock_step:
        at, dt = _interval_pair(args.clock_step, "--clock-step", "T:DT, e.g. 10:-10")
        step = {"clock_step_at": at, "clock_step": dt}
    faults = Faults(loss=args.loss, latency=args.latency, jitter=args.jitter,
                    blackouts=tuple(args.blackout), invalid_at=tuple(args.invalid_at),
                    jump_at=tuple(args.jump_at), heartbeat_gaps=tuple(args.heartbeat_gap),
                    ahead_at=tuple(args.ahead_at), stray_every=args.stray_every,
                    truncate_every=args.truncate_every, seed=args.fault_seed, **step)
    _check_output(args.summary, "--summary")
    _check_output(args.log, "--log")
    result = run_sitl(scenario, args.link, faults=faults, time_scale=args.time_scale,
                      reply_wait=args.reply_wait, log=args.log, pose_message=args.pose_message,
                      progress=_print, overwrite=args.overwrite, key=_key(args),
                      link_id=args.link_id, wait_serve=args.wait_serve,
                      foxglove=args.foxglove)
    _write_json(args.summary, result)
    for k in ("ed_ss", "etheta_ss_mean", "surge_ss"):
        _print(f"  {k:20s} {result['metrics'][k]}")
    return exit_code(result["status"])


def _interval_pair(text, option, form):
    try:
        a, b = (float(v) for v in text.split(":"))
    except ValueError:
        raise BsrtrackError(f"{option} {text!r} must be {form}") from None
    return a, b


def cmd_keygen(args):
    from .link import write_key
    write_key(args.file)
    _print(f"wrote a 32-byte MAVLink signing key to {args.file} (mode 0600); give the same file "
           "to serve and the robot (--key)")
    return 0


def cmd_warm_up(args):
    import time

    from ..scenario import load_scenario
    from .failsafe import FailsafeConfig
    from .serve import _warm_up
    from .sitl import warm_up_plant
    names = args.scenario or ["adrc-plus-circle", "paper-circle", "tuned-pid", "tuned-smc"]
    for name in names:
        t0 = time.monotonic()
        sc = load_scenario(name, args.set)
        _warm_up(sc, FailsafeConfig())
        warm_up_plant(sc)
        _print(f"warm-up: {name} ({type(sc.controller).__name__}) ready in "
               f"{time.monotonic() - t0:.1f} s")
    return 0


def cmd_log_report(args):
    from .report import write_report
    s = write_report(args.log, args.out, sitl=args.sitl, figures=not args.no_figures,
                     overwrite=args.overwrite)
    _print(f"{s['replies']} replies, {s['deadline_misses']} deadline misses "
           f"({s['deadline_miss_rate']:.4%}), {len(s['failsafe_transitions'])} failsafe "
           f"transitions, all switched within a period: {s['all_within_period']}")
    _print(f"wrote {args.out or f'bsrtrack-results/{_stem(args.log)}-report/latest'}")
    return 0


def cmd_replay(args):
    from .report import replay_log
    r = replay_log(args.log)
    _print(json.dumps(r, indent=2))
    if not r["identical"]:
        print(f"bsrtrack: replay differs: {r['first_mismatch']}", file=sys.stderr)
    return 0 if r["identical"] else 1


def _stem(path):
    from pathlib import Path
    return Path(path).stem


def add_commands(sub):
    """Add the four subcommands to an argparse subparsers object."""
    s = sub.add_parser("serve", help="run the scenario's controller on a MAVLink robot")
    s.add_argument("scenario", help="scenario name or TOML file")
    s.add_argument("--link", required=True,
                   help="udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or /dev/ttyUSB0:115200")
    s.add_argument("--log", help="MCAP log to write (FILE.mcap)")
    s.add_argument("--foxglove", metavar="[HOST:]PORT",
                   help="also publish the log's channels live to Foxglove (WebSocket server)")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value (repeatable)")
    s.add_argument("--failsafe", action="append", default=[], metavar="KEY=VALUE",
                   help="failsafe option, e.g. pose_timeout=3, safe_output=off, "
                        "on_recovery=resume (repeatable)")
    s.add_argument("--start-on-command", action="store_true",
                   help="start the reference at MAV_CMD_MISSION_START, not the first pose")
    s.add_argument("--start-after", type=float, metavar="S",
                   help="start the reference at the first pose S s after serve starts")
    s.add_argument("--time-scale", type=float, default=1.0,
                   help="simulated seconds per wall second (the same as the sitl's)")
    s.add_argument("--idle-stop", type=float, metavar="S",
                   help="stop after S wall-clock seconds without a pose, once poses have come")
    s.add_argument("--summary", help="write the run's summary JSON here")
    s.add_argument("--overwrite", action="store_true", help="replace an existing log")
    s.add_argument("--robot-id", default="1:1", metavar="SYS:COMP",
                   help="the robot's MAVLink system and component: poses and heartbeats are "
                        "taken from it only (default 1:1)")
    s.add_argument("--ground-id", action="append", default=[], metavar="SYS:COMP",
                   help="a ground station whose MAV_CMD_MISSION_START is obeyed (repeatable; "
                        "default 255:190)")
    _signing_args(s, 0)
    s.set_defaults(fn=cmd_serve)

    s = sub.add_parser("sitl", help="the scenario's robot as a MAVLink vehicle (software in "
                                    "the loop)")
    s.add_argument("scenario", help="scenario name or TOML file")
    s.add_argument("--link", required=True, help="where serve listens, e.g. "
                                                 "udpout:127.0.0.1:14550")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value (repeatable)")
    s.add_argument("--loss", type=float, default=0.0, help="packet loss probability, each way")
    s.add_argument("--latency", type=float, default=0.0, help="one-way latency [s]")
    s.add_argument("--jitter", type=float, default=0.0, help="extra U(0, J) delay [s]")
    s.add_argument("--blackout", type=_interval, action="append", default=[],
                   metavar="START:END", help="camera blackout [s] (repeatable)")
    s.add_argument("--invalid-at", type=float, action="append", default=[], metavar="T",
                   help="send a NaN pose at T [s] (repeatable)")
    s.add_argument("--jump-at", type=float, action="append", default=[], metavar="T",
                   help="send a pose 0.5 m off at T [s] (repeatable)")
    s.add_argument("--heartbeat-gap", type=_interval, action="append", default=[],
                   metavar="START:END", help="no heartbeat in this interval [s] (repeatable)")
    s.add_argument("--propeller-fail", metavar="INDEX:TIME[:MODE]",
                   help="propeller INDEX (0-3) fails at TIME [s], dead or stuck")
    s.add_argument("--fault-seed", type=int, default=0, help="seed of the network faults")
    s.add_argument("--time-scale", type=float, default=1.0,
                   help="simulated seconds per wall second (the same as serve's)")
    s.add_argument("--reply-wait", type=float, default=0.005,
                   help="longest wait for the reply to a pose [wall s]")
    s.add_argument("--pose-message", default="ATT_POS_MOCAP",
                   help="ATT_POS_MOCAP or VISION_POSITION_ESTIMATE")
    s.add_argument("--ahead-at", type=float, action="append", default=[], metavar="T",
                   help="send the pose at T [s] stamped one hour ahead (repeatable)")
    s.add_argument("--clock-step", metavar="T:DT",
                   help="from T [s] on, stamp poses DT [s] off (a reboot: DT < 0)")
    s.add_argument("--stray-every", type=float, default=0.0, metavar="S",
                   help="a stray 0xFD/0xFE byte before one pose every S s")
    s.add_argument("--truncate-every", type=float, default=0.0, metavar="S",
                   help="one pose's datagram cut short every S s")
    s.add_argument("--log", help="MCAP log of the plant side")
    s.add_argument("--foxglove", metavar="[HOST:]PORT",
                   help="also publish the log's channels live to Foxglove (WebSocket server)")
    s.add_argument("--summary", help="write metrics and link statistics JSON here")
    s.add_argument("--overwrite", action="store_true", help="replace an existing log")
    s.add_argument("--wait-serve", type=float, default=300.0, metavar="S",
                   help="wall seconds to wait for serve's first HEARTBEAT (default 300)")
    _signing_args(s, 1)
    s.set_defaults(fn=cmd_sitl)

    s = sub.add_parser("log-report", help="figures and summary of a serve log")
    s.add_argument("log", help="MCAP log written by serve --log")
    s.add_argument("--sitl", help="the SITL's log of the same run (true tracking error)")
    s.add_argument("--out", help="output folder (default bsrtrack-results/LOG-report/<timestamp>)")
    s.add_argument("--no-figures", action="store_true", help="skip the figure")
    s.add_argument("--overwrite", action="store_true", help="replace earlier results in --out")
    s.set_defaults(fn=cmd_log_report)

    s = sub.add_parser("replay", help="re-run the controller on a serve log; forces must be "
                                      "bit-identical")
    s.add_argument("log", help="MCAP log written by serve --log")
    s.set_defaults(fn=cmd_replay)

    s = sub.add_parser("keygen", help="make a MAVLink 2 signing key file (mode 0600)")
    s.add_argument("file", help="key file to create (refused if it exists)")
    s.set_defaults(fn=cmd_keygen)

    s = sub.add_parser("warm-up", help="compile serve's and sitl's kernels into the cache now")
    s.add_argument("scenario", nargs="*", help="scenarios (default: one of each controller)")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value (repeatable)")
    s.set_defaults(fn=cmd_warm_up)


def _signing_args(s, link_id):
    s.add_argument("--key", metavar="FILE",
                   help="MAVLink 2 signing key (bsrtrack keygen): sign every packet, refuse "
                        "unsigned, wrongly signed and replayed ones")
    s.add_argument("--link-id", type=int, default=link_id, metavar="N",
                   help=f"signing link id of the packets sent (0-255, default {link_id})")
