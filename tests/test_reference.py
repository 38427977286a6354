"""The generated scenario reference names every key the loader accepts."""

import dataclasses
import re

import pytest

from bsrtrack._reference import scenario_keys, scenario_reference
from bsrtrack.disturbances import ForceEvent
from bsrtrack.scenario import CONTROLLERS, scenario_from_dict
from bsrtrack.trajectories import TRAJECTORIES


def _flat(d, prefix=""):
    for k, v in d.items():
        key = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict):
            yield from _flat(v, key)
        else:
            yield key


def _keys_the_loader_accepts():
    """Keys of real scenarios, one per controller type, built by the loader itself."""
    keys = set()
    for ctype in CONTROLLERS:
        sc = scenario_from_dict({"controller": {"type": ctype}})
        keys |= {k for k in _flat(sc.to_dict()) if k not in ("trajectory.kind", "controller.type")}
    for cls in TRAJECTORIES.values():
        keys |= {f"trajectory.{f.name}" for f in dataclasses.fields(cls)
                 if f.init and not f.name.startswith("_")}
    keys |= {f"disturbance.events[].{f.name}" for f in dataclasses.fields(ForceEvent)}
    keys.discard("disturbance.events")
    return keys


@pytest.fixture(scope="module")
def text():
    return scenario_reference().replace("\\[", "[")  # as rendered


def test_every_key_is_in_the_reference(text):
    missing = sorted(k for k in _keys_the_loader_accepts() if f"| `{k}` |" not in text)
    assert not missing, f"keys missing from the scenario reference: {missing}"


def test_every_row_says_what_the_key_means(text):
    rows = [ln for ln in text.splitlines() if ln.startswith("| `")]
    assert len(rows) == len(scenario_keys()) > 200
    cells = [[c.strip() for c in re.split(r"(?<!\\)\|", r)[1:-1]] for r in rows]
    assert all(len(c) == 5 for c in cells)
    blank = [c[0] for c in cells if not c[4]]
    assert not blank, f"keys without a meaning: {blank}"


def test_ranges_come_from_the_checks(text):
    row = next(ln for ln in text.splitlines() if ln.startswith("| `simulation.substeps` |"))
    assert "integer in [1, 10000]" in row and "| `2` |" in row
    row = next(ln for ln in text.splitlines() if ln.startswith("| `plant.m11` |"))
    assert "> 0" in row and "[kg]" in row
