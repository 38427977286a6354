"""Every spec file is read by one validator (`bsrtrack.config.build`) and refuses a wrong key
or type with the scenario's one-line format."""

import re

import pytest

from bsrtrack import load_scenario
from bsrtrack.config import build, check_seed
from bsrtrack.errors import ConfigError
from bsrtrack.experiments.comparison import load_spec
from bsrtrack.experiments.sweep import load_sweep_spec
from bsrtrack.experiments.tune import load_tune_config

UNKNOWN = re.compile(r"^unknown key ([\w.\[\]]+); valid keys( of [\w.]+)?: [\w, ]+$")
INTEGER = re.compile(r"^[\w.]+ must be an integer, got 2\.5$")

SCENARIO = 'name = "s"\n[simulation]\nduration = 10.0\n'
SWEEP = '[sweep]\nscenario = "paper-circle"\n[sweep.vary]\n"plant.m11" = [3.0, 4.0]\n'
TUNE = ('[tune]\nscenarios = ["paper-circle-los"]\ntrials = 2\n'
        '[tune.params]\n"controller.yaw.kp" = { low = 0.05, high = 0.2 }\n')
COMPARISON = ('[comparison]\ndraws = 2\n[controllers.adrc]\ntype = "adrc"\n'
              '[paths.line]\nset = "design"\nkind = "straight"\n[conditions.nominal]\n'
              'draw = ["pose"]\n')
COMPARE = ('[compare]\nseeds = 2\n[controllers.adrc]\ntype = "adrc"\n'
           '[trajectories.line]\nkind = "straight"\n[conditions.nominal]\nset = []\n')


def _loader(kind):
    return {"scenario": load_scenario, "sweep": load_sweep_spec, "tune": load_tune_config,
            "compare": load_spec, "comparison": load_spec}[kind]


@pytest.mark.parametrize("kind, text, unknown, integer", [
    ("scenario", SCENARIO, ("[simulation]\n", "[simulation]\ncolour = 1\n"),
     ("duration = 10.0\n", "duration = 10.0\nsubsteps = 2.5\n")),
    ("sweep", SWEEP, ("[sweep]\n", "[sweep]\ncolour = 1\n"),
     ("[sweep]\n", "[sweep]\nseeds = 2.5\n")),
    ("tune", TUNE, ("trials = 2\n", "trials = 2\ncolour = 1\n"),
     ("trials = 2\n", "trials = 2.5\n")),
    ("compare", COMPARE, ("[compare]\n", "[compare]\ncolour = 1\n"),
     ("seeds = 2\n", "seeds = 2.5\n")),
    ("comparison", COMPARISON, ("[comparison]\n", "[comparison]\ncolour = 1\n"),
     ("draws = 2\n", "draws = 2.5\n")),
])
def test_wrong_key_and_type_same_line_everywhere(tmp_path, kind, text, unknown, integer):
    ok = tmp_path / "ok.toml"
    ok.write_text(text)
    _loader(kind)(ok)  # the spec itself is valid
    for (old, new), pattern in ((unknown, UNKNOWN), (integer, INTEGER)):
        bad = tmp_path / "bad.toml"
        bad.write_text(text.replace(old, new, 1))
        with pytest.raises(ConfigError) as exc:
            _loader(kind)(bad)
        assert pattern.match(str(exc.value)), f"{kind}: {exc.value}"


@pytest.mark.parametrize("kind, text", [("sweep", SWEEP), ("tune", TUNE), ("compare", COMPARE),
                                        ("comparison", COMPARISON)])
def test_a_byte_order_mark_is_read_and_a_folder_refused(tmp_path, kind, text):
    p = tmp_path / "bom.toml"
    p.write_bytes(b"\xef\xbb\xbf" + text.encode())
    _loader(kind)(p)
    with pytest.raises(ConfigError, match="not a regular file|does not exist"):
        _loader(kind)(tmp_path)


def test_comparison_entries_read_like_a_scenario(tmp_path):
    """Controllers, paths and conditions of a comparison spec: their own keys and the
    scenario's tables they hold, with the scenario's lines."""
    p = tmp_path / "c.toml"
    for old, new, pattern in (
            ('kind = "straight"\n', 'kind = "straight"\ncolour = 1\n', UNKNOWN),
            ('draw = ["pose"]\n', 'draw = ["pose"]\ncolour = 1\n', UNKNOWN),
            ('type = "adrc"\n', 'type = "adrc"\ndraws = 2.5\n', INTEGER),
            ('type = "adrc"\n', 'type = "adrc"\nlos_gain = "x"\n',
             r"^controllers\.adrc\.los_gain must be a number, got 'x'$"),
            ('draw = ["pose"]\n', 'draw = ["spin"]\n',
             r"^conditions\.nominal\.draw must name some of 'plant', 'pose', 'current', "
             r"got 'spin'$"),
            ('draw = ["pose"]\n', 'draw = ["pose"]\nset = ["initial.pose=[0, 0, 0]"]\n',
             r"^conditions\.nominal\.set initial\.pose: initial belongs to the comparison"),
            ('set = "design"\n', 'set = "tuning"\n',
             r"^paths\.line\.set must be one of 'held-out', 'missions', 'design', "
             r"got 'tuning'$"),
            ('[paths.line]\nset = "design"\nkind = "straight"\n', '[paths.nowhere]\n',
             r"^paths\.nowhere: no trajectory keys \(kind = \.\.\.\) and no catalogue path"),
            ('draw = ["pose"]\n', 'draw = ["pose"]\nset = ["camera.latency=-1"]\n',
             r"^conditions\.nominal\.set: camera\.latency must be"),
            ('[comparison]\n', '[comparison]\nbase = "nope"\n',
             r"^comparison\.base: unknown scenario 'nope'"),
            ('[controllers.adrc]\ntype = "adrc"\n', '[controllers.adrc]\npreset = "nope"\n',
             r"^controllers\.adrc\.preset: unknown scenario 'nope'")):
        p.write_text(COMPARISON.replace(old, new, 1))
        with pytest.raises(ConfigError) as exc:
            load_spec(p)
        assert re.match(pattern, str(exc.value)) if isinstance(pattern, str) \
            else pattern.match(str(exc.value)), str(exc.value)


def test_build_requires_fields_without_defaults():
    import dataclasses

    @dataclasses.dataclass(frozen=True)
    class Needs:
        a: int
        b: float = 1.0

    with pytest.raises(ConfigError, match=r"^x\.a is required$"):
        build(Needs, {"b": 2.0}, "x")
    assert build(Needs, {"a": 2}, "x") == Needs(2, 1.0)


def test_seeds_are_checked_once():
    assert check_seed(5) == 5
    for bad in (-1, 2**63, 2.5, True, "3"):
        with pytest.raises(ConfigError, match=r"^seed must be an integer from 0 to "
                                              r"9223372036854775807, got "):
            check_seed(bad)


def test_failsafe_options_read_like_a_scenario(capsys):
    pytest.importorskip("pymavlink")
    from bsrtrack.cli import main
    for option, pattern in (("bogus=1", UNKNOWN), ("recover_poses=2.5", INTEGER)):
        assert main(["serve", "paper-circle", "--link", "udpin:127.0.0.1:1", "--failsafe",
                     option]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("bsrtrack: error: ") and err.count("\n") == 0
        assert pattern.match(err.removeprefix("bsrtrack: error: ")), err


def test_scenario_files_bom_folder_and_fifo(tmp_path):
    import os
    bom = tmp_path / "bom.toml"
    bom.write_bytes(b"\xef\xbb\xbf" + SCENARIO.encode())
    assert load_scenario(bom).simulation.duration == 10.0
    with pytest.raises(ConfigError, match=r"is a folder, not a scenario file"):
        load_scenario(tmp_path)
    fifo = tmp_path / "pipe.toml"
    os.mkfifo(fifo)
    with pytest.raises(ConfigError, match=r"^scenario file '.*pipe\.toml' is not a regular file$"):
        load_scenario(fifo)  # refused before anything would block on reading it


def test_gymnasium_options_read_like_a_scenario():
    gym = pytest.importorskip("gymnasium")
    import bsrtrack.gym  # noqa: F401  (registers the environments)
    from bsrtrack.gym import TrackVectorEnv
    with pytest.raises(ConfigError) as exc:
        gym.make("bsrtrack/Track-v0", colour=1)
    assert UNKNOWN.match(str(exc.value)) and "valid keys of env: action," in str(exc.value)
    with pytest.raises(ConfigError, match=r"^env\.lost_distance must be a number, got 'far'$"):
        gym.make("bsrtrack/Track-v0", lost_distance="far")
    with pytest.raises(ConfigError, match=r"^env\.reward_weights must be 3 numbers"):
        TrackVectorEnv(num_envs=2, reward_weights=(1.0, 0.1))
    with pytest.raises(ConfigError) as exc:
        TrackVectorEnv(num_envs=2, colour=1)
    assert UNKNOWN.match(str(exc.value))
