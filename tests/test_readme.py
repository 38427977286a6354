"""The README and docs stay true: the example scenario of docs/scenarios.md loads and converges,
the README's Quick start has two commands and the README is a front door (at most 200 lines)."""

import re
from pathlib import Path

from bsrtrack import load_scenario, simulate

README = Path(__file__).resolve().parents[1] / "README.md"
SCENARIOS = README.parent / "docs" / "scenarios.md"


def test_readme_is_a_front_door():
    assert len(README.read_text(encoding="utf-8").splitlines()) <= 200


def test_example_scenario_runs(tmp_path):
    text = SCENARIOS.read_text(encoding="utf-8")
    block = re.search(r"```toml\n(name = \"my-robot\".*?)```", text, re.S).group(1)
    path = tmp_path / "my-robot.toml"
    path.write_text(block)
    res = simulate(load_scenario(path), record_every=0)
    assert res.success and res.metrics["converged"]


def test_quick_start_has_exactly_two_commands():
    text = README.read_text(encoding="utf-8")
    section = text.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"```bash\n(.*?)```", section, re.S).group(1)
    commands = [ln for ln in block.splitlines() if ln.strip() and not ln.startswith("#")]
    assert commands == ['pip install . && bsrtrack reproduce',
                        'pip install ".[test]" && python -m pytest']
