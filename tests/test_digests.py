"""Every shipped scenario gives the same trace and metrics, bit for bit.

The digests in ``tests/data/digests.json`` were recorded from the code as
it stood before the package was restructured; a change that moves code
around must leave them all equal.  A change that is *meant* to change a
run (a new default, a new option turned on in a preset) re-records them
on purpose::

    BSRTRACK_RECORD_DIGESTS=1 python -m pytest tests/test_digests.py

and says so in CHANGELOG.md.  Digests are kept per trace column and per
metric, so adding a column or a metric does not invalidate the others.
"""

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pytest

import bsrtrack as bt

DIGESTS = Path(__file__).parent / "data" / "digests.json"
RECORD = os.environ.get("BSRTRACK_RECORD_DIGESTS") == "1"


def _sha(a):
    return hashlib.sha256(np.ascontiguousarray(a, dtype=np.float64).tobytes()).hexdigest()[:16]


def _digest_run(res):
    cols = {n: _sha(res[n]) for n in res.names}
    mets = {k: (None if v is None else float(v).hex()) for k, v in res.metrics.items()
            if v is None or isinstance(v, (int, float))}
    return {"status": res.status, "columns": cols, "metrics": mets}


def _digest_batch():
    sc = bt.load_scenario("paper-circle-los")
    over = {"plant.m11": 8.0 + 0.5 * np.arange(4), "plant.d33": 0.2 + 0.02 * np.arange(4)}
    res = bt.simulate_batch(sc, seeds=range(4), overrides=over, progress=None)
    return {"metrics": {k: _sha(v) for k, v in res.metrics.items()},
            "status": [str(s) for s in res.status]}


def _current():
    out = {name: _digest_run(bt.simulate(bt.load_scenario(name), seed=0, progress=None))
           for name in bt.list_scenarios()}
    out["batch:paper-circle-los"] = _digest_batch()
    return out


@pytest.fixture(scope="module")
def current():
    return _current()


def test_digests_recorded_or_record(current):
    if RECORD:
        DIGESTS.write_text(json.dumps(current, indent=1, sort_keys=True) + "\n")
    assert DIGESTS.exists(), "no recorded digests: run with BSRTRACK_RECORD_DIGESTS=1"


@pytest.mark.parametrize("name", sorted(json.loads(DIGESTS.read_text())) if DIGESTS.exists()
                         else [])
def test_same_bits_as_recorded(current, name):
    want = json.loads(DIGESTS.read_text())[name]
    got = current.get(name)
    assert got is not None, f"recorded scenario {name} is no longer shipped"
    if name.startswith("batch:"):
        assert got["status"] == want["status"]
        changed = [m for m, d in want["metrics"].items() if got["metrics"].get(m) != d]
        assert not changed, f"{name}: metrics changed: {changed}"
        return
    assert got["status"] == want["status"]
    changed = [c for c, d in want["columns"].items() if got["columns"].get(c) != d]
    assert not changed, f"{name}: trace columns changed: {changed}"
    changed = [m for m, d in want["metrics"].items() if got["metrics"].get(m) != d]
    assert not changed, f"{name}: metrics changed: {changed}"
