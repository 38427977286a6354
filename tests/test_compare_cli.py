"""``bsrtrack compare`` and ``bsrtrack protocol``: options become a spec, mistakes one line."""

import pytest

from bsrtrack.cli import main
from bsrtrack.experiments.comparison import runner as R


@pytest.fixture
def ran(monkeypatch):
    """The specs the commands would run (nothing runs)."""
    specs = []

    def fake(spec, out=None, *args, **kwargs):
        specs.append((spec, out))
        return {}
    monkeypatch.setattr(R, "run_comparison", fake)
    return specs


def test_protocol_options_select_the_protocol_spec(ran, tmp_path):
    assert main(["protocol", "--draws", "7", "--nmpc-draws", "3", "--missions-only",
                 "--seed", "9", "--out", str(tmp_path / "p")]) == 0
    spec, out = ran[-1]
    assert spec.name == "protocol" and out == str(tmp_path / "p")
    assert (spec.draws, spec.seed) == (7, 9) and spec.draws_of("nmpc") == 3
    assert {e.set for e in spec.paths.values()} == {"missions"} and len(spec.paths) == 4
    assert "mismatch-paper-pose" not in spec.conditions  # its paths are not missions
    main(["protocol", "--no-nmpc", "--held-out-only", "--draws", "2"])
    spec, out = ran[-1]
    assert "nmpc" not in spec.controllers and out == "bsrtrack-results/protocol"
    assert {e.set for e in spec.paths.values()} == {"held-out", "missions"}
    main(["protocol", "--nmpc-only", "--design-only", "--nmpc-draws", "500", "--draws", "50"])
    spec, _ = ran[-1]
    assert list(spec.controllers) == ["nmpc"] and spec.draws_of("nmpc") == 50
    assert spec.draws == 50 and {e.set for e in spec.paths.values()} == {"design"}
    assert list(spec.conditions["mismatch-paper-pose"].paths) == ["straight", "circle"]


def test_compare_options_select_any_spec(ran, tmp_path):
    assert main(["compare", "--out", str(tmp_path / "c")]) == 0
    assert ran[-1][0].name == "protocol" and ran[-1][0].draws == 1000
    main(["compare", "grid", "--seeds", "3", "--controllers", "adrc", "pid", "--paths", "circle",
          "--out", str(tmp_path / "g")])
    spec, _ = ran[-1]
    assert spec.name == "grid" and spec.draws == 3 and list(spec.controllers) == ["adrc", "pid"]
    assert list(spec.paths) == ["circle"] and len(spec.conditions) == 3
    main(["compare", "docs/examples/compare-held-out.toml", "--draws", "4", "--sets", "held-out",
          "--out", str(tmp_path / "e")])
    assert ran[-1][0].name == "compare-held-out" and ran[-1][0].draws_of("nmpc") == 4


@pytest.mark.parametrize("argv, message", [
    (["protocol", "--draws", "0"], "--draws must be >= 1, got 0"),
    (["protocol", "--nmpc-draws", "-1"], "--nmpc-draws must be >= 0, got -1"),
    (["protocol", "--merge", "NOWHERE"], "holds no comparison (no comparison.json)"),
    (["protocol", "--nmpc-only", "--no-nmpc"], "--nmpc-only with --no-nmpc"),
    (["compare", "--draws", "0"], "--draws must be >= 1, got 0"),
    (["compare", "--seed", "-3"], "--seed must be an integer from 0 to"),
    (["compare", "no-such-spec"], "comparison spec 'no-such-spec' does not exist"),
    (["compare", "--controllers", "lqr"], "unknown controller 'lqr'; controllers of the spec "
                                          "'protocol': adrc, adrc-plus, pid, smc, nmpc"),
    (["compare", "--sets", "tuning"], "unknown set 'tuning'; sets: held-out, missions, design"),
    (["compare", "grid", "--sets", "missions"], "no path of the spec 'grid' is in the sets"),
    (["compare", "--merge", "x"], "--merge needs --out"),
    (["compare", "--draws", "3", "--seeds", "4"], "--draws 3 and --seeds 4 disagree"),
    (["compare", "--presets", "NOWHERE"], "--presets NOWHERE: no such folder"),
])
def test_mistakes_are_one_line_and_exit_2(ran, capsys, tmp_path, monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and message in err, err
    assert not ran


def test_the_python_snippet_of_the_guide_runs(tmp_path, monkeypatch):
    """docs/compare-command.md's Python example, on 2 draws instead of 100."""
    import re
    from pathlib import Path
    guide = Path(__file__).resolve().parents[1] / "docs" / "compare-command.md"
    (code,) = re.findall(r"```python\n(.*?)```", guide.read_text(encoding="utf-8"), re.S)
    assert "with_draws(100)" in code and "n=100" in code
    monkeypatch.chdir(tmp_path)
    env = {}
    exec(code.replace("100", "2"), env)  # noqa: S102  (the documented example, as written)
    assert set(env["summary"]["held_out"]) == {"figure-eight-1.0", "figure-eight-2.5",
                                               "sinusoid-0.5", "sinusoid-0.2-fast", "spline-a",
                                               "spline-b"}
    assert env["cell"]["metrics"]["ed_ss"].shape == (2,) and len(env["cell"]["status"]) == 2
    assert (tmp_path / "results" / "adrc-plus-held-out" / "runs.parquet").is_file()
