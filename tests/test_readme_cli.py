"""The documented commands work as written: the Quick start twice in a row, and the
Command line block of docs/getting-started.md top to bottom."""

import json
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import bsrtrack
from bsrtrack.cli import build_parser
from bsrtrack.experiments.reproduce import PRESETS

README = Path(__file__).resolve().parents[1] / "README.md"
GUIDE = README.parent / "docs" / "getting-started.md"
#: Commands of the block that take more than a few seconds: parsed in the default
#: suite, run as written under ``-m slow``.
LONG = ("reproduce", "compare", "adrc-plus", "animate", "sweep", "tune", "protocol")


def _cli_block():
    text = GUIDE.read_text(encoding="utf-8")
    section = text.split("## Command line", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"```bash\n(.*?)```", section, re.S).group(1)
    return [shlex.split(ln, comments=True) for ln in block.splitlines() if ln.strip()]


def _bsrtrack(argv, cwd):
    return subprocess.run([sys.executable, "-m", "bsrtrack", *argv], cwd=cwd,
                          capture_output=True, text=True, timeout=900)


def test_every_command_of_the_block_parses():
    commands = _cli_block()
    assert len(commands) >= 8
    for argv in commands:
        assert argv[0] == "bsrtrack"
        build_parser().parse_args(argv[1:])  # raises on an unknown option or subcommand


def _quick_start_twice(cwd, extra=()):
    for _ in range(2):  # the Quick start's `bsrtrack reproduce`, twice in a row
        proc = _bsrtrack(["reproduce", *extra], cwd)
        assert proc.returncode == 0, proc.stderr
    runs = [p for p in (cwd / "bsrtrack-results" / "reproduce").iterdir() if p.name != "latest"]
    assert len(runs) == 2 and all((p / "REPORT.md").is_file() for p in runs)
    latest = (cwd / "bsrtrack-results" / "reproduce" / "latest").resolve()
    assert latest == max(runs)
    rep = bsrtrack.load_results(latest)
    assert rep.kind == "reproduce" and rep.status == "completed"
    assert set(rep.runs) == set(PRESETS)
    circle = rep.runs["paper-circle"]
    assert circle.status == "tracking" and circle.seed == 0
    assert circle.metrics["ed_ss"] == rep.summary["scenarios"]["paper-circle"]["ed_ss"]
    assert len(circle["e_d"]) == circle.scenario.simulation.n_steps


def _run_block(cwd, long):
    # The block names the example specs by their path in the repository.
    shutil.copytree(README.parent / "docs" / "examples", cwd / "docs" / "examples",
                    dirs_exist_ok=True)
    for argv in _cli_block():
        if (argv[1] in LONG) != long:
            continue
        proc = _bsrtrack(argv[1:], cwd)
        assert proc.returncode == 0, (argv, proc.stderr)


def test_quick_start_twice_then_the_cli_block(tmp_path):
    """Default suite: the Quick start without figures (the same folder logic), the quick
    commands of the block as written."""
    _quick_start_twice(tmp_path, ["--no-figures"])
    _run_block(tmp_path, long=False)
    mine = json.loads((tmp_path / "results" / "mine" / "summary.json").read_text())
    again = json.loads((tmp_path / "results" / "again" / "summary.json").read_text())
    assert mine["seed"] == again["seed"] == 3 and mine["metrics"] == again["metrics"]
    assert (tmp_path / "results" / "mine" / "yaw.pdf").read_bytes().startswith(b"%PDF-")
    from strict_json_check import assert_strict_json
    assert assert_strict_json(tmp_path) >= 8  # every JSON file the commands wrote


@pytest.mark.slow
def test_quick_start_twice_and_the_long_commands_as_written(tmp_path):
    _quick_start_twice(tmp_path)
    _run_block(tmp_path, long=True)
    from strict_json_check import assert_strict_json
    assert assert_strict_json(tmp_path) >= 10  # reproduce, compare, sweep, tune, protocol...

