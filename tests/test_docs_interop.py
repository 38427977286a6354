"""The Gymnasium and python-control snippets of docs/interop.md run and say what they compute."""

import re
from pathlib import Path

import numpy as np
import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def _blocks():
    section = (README.parent / "docs" / "interop.md").read_text(encoding="utf-8")
    return re.findall(r"```python\n(.*?)```", section, re.S)


def test_gymnasium_snippet_runs():
    pytest.importorskip("gymnasium")
    ns = {}
    exec(_blocks()[0], ns)  # noqa: S102
    assert ns["obs"].shape == (1024, 13) and ns["rewards"].shape == (1024,)


def test_python_control_snippet_runs_and_its_numbers_hold():
    pytest.importorskip("control")
    ns = {}
    code = _blocks()[1]
    exec(code, ns)  # noqa: S102
    m = ns["channel_margins"](ns["ch"])
    pm, dm = re.search(r"# ([\d.]+) deg, ([\d.]+) s", code).groups()
    assert round(m["pm"], 1) == float(pm) and round(m["delay_margin"], 3) == float(dm)
    import bsrtrack as bt
    np.testing.assert_allclose(ns["resp"].states[:6], bt.simulate(ns["sc"]).states, atol=1e-12)
