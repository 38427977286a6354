"""Subcommands ``serve``, ``sitl``, ``log-report`` and ``replay`` (registered by ``bsrtrack.cli``)."""

import json
import sys

from ..errors import BsrtrackError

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
    from .failsafe import FailsafeConfig
    kw = {}
    for item in args.failsafe:
        key, sep, value = item.partition("=")
        if not sep:
            raise BsrtrackError(f"--failsafe {item!r} must look like KEY=VALUE, "
                                "e.g. pose_timeout=5")
        kw[key.strip()] = value.strip()
    import dataclasses
    fields = {f.name: f.type for f in dataclasses.fields(FailsafeConfig)}
    out = {}
    for key, value in kw.items():
        if key not in fields:
            raise BsrtrackError(f"unknown failsafe option {key!r}; valid: {', '.join(fields)}")
        tp = fields[key]
        try:
            out[key] = value if tp is str else (int(value) if tp is int else float(value))
        except ValueError:
            raise BsrtrackError(f"--failsafe {key} must be {tp.__name__}, got {value!r}") from None
    return FailsafeConfig(**out)


def _write_json(path, obj):
    if path:
        from ..io import atomic_write_json
        atomic_write_json(path, obj)


def cmd_serve(args):
    from ..scenario import load_scenario
    from .serve import serve
    scenario = load_scenario(args.scenario, args.set)
    summary = serve(scenario, args.link, log=args.log, config=_failsafe_config(args),
                    start_on_command=args.start_on_command, start_after=args.start_after,
                    time_scale=args.time_scale,
                    idle_stop=args.idle_stop, progress=_print, overwrite=args.overwrite,
                    foxglove=args.foxglove)
    _write_json(args.summary, summary)
    ok = summary["stopped"] in ("completed", "interrupted") or summary["stopped"].startswith(
        "no pose for")
    return 0 if ok else 1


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
    faults = Faults(loss=args.loss, latency=args.latency, jitter=args.jitter,
                    blackouts=tuple(args.blackout), invalid_at=tuple(args.invalid_at),
                    jump_at=tuple(args.jump_at), heartbeat_gaps=tuple(args.heartbeat_gap),
                    seed=args.fault_seed)
    result = run_sitl(scenario, args.link, faults=faults, time_scale=args.time_scale,
                      reply_wait=args.reply_wait, log=args.log, pose_message=args.pose_message,
                      progress=_print, overwrite=args.overwrite, foxglove=args.foxglove)
    _write_json(args.summary, result)
    for k in ("ed_ss", "etheta_ss_mean", "surge_ss"):
        _print(f"  {k:20s} {result['metrics'][k]}")
    from ..cli import EXIT_STATUS
    return EXIT_STATUS[result["status"]]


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
    s.add_argument("--log", help="MCAP log of the plant side")
    s.add_argument("--foxglove", metavar="[HOST:]PORT",
                   help="also publish the log's channels live to Foxglove (WebSocket server)")
    s.add_argument("--summary", help="write metrics and link statistics JSON here")
    s.add_argument("--overwrite", action="store_true", help="replace an existing log")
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
