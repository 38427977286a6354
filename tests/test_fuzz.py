"""Fuzzing: mutated scenarios and garbage arguments, with numba's bounds checks on.

tests/fuzz_driver.py runs the cases in a subprocess compiled with
``NUMBA_BOUNDSCHECK=1`` (in a cache folder of its own, so nothing compiled
without the checks is reused): a crash of the interpreter, a hang past the
timeout, a traceback or a multi-line error fails the test.  About 60% of the
cases are scenarios (types, values and keys mutated, extreme valid values
included), 20% per-run batch overrides checked against the file path's
message, 20% public functions fed garbage.
"""

import collections
import json
import os
import subprocess
import sys
from pathlib import Path

from bsrtrack.simulation import STATUSES

N_CASES = 320
DRIVER = Path(__file__).with_name("fuzz_driver.py")


def test_fuzz_with_bounds_checks(tmp_path):
    env = dict(os.environ, NUMBA_BOUNDSCHECK="1", NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    proc = subprocess.run([sys.executable, str(DRIVER), str(N_CASES), "2026"], env=env,
                          capture_output=True, text=True, timeout=240)
    rows = [json.loads(line) for line in proc.stdout.splitlines()]
    # A negative return code is a signal (SIGSEGV: -11): the interpreter crashed.
    assert proc.returncode == 0, (proc.returncode, proc.stderr[-2000:])
    assert rows[0] == {"case": -1, "kind": "canary", "outcome": "value",
                       "detail": "boundscheck on"}
    assert rows[-1]["kind"] == "done" and len(rows) == N_CASES + 2
    bad = [r["detail"] for r in rows if r["outcome"] == "traceback"]
    assert not bad, "\n\n".join(bad[:3])
    count = collections.Counter((r["kind"], r["outcome"]) for r in rows)
    # The mix is meaningful: many runs and many refusals of each kind.
    assert count["scenario", "status"] >= 60 and count["scenario", "error"] >= 60
    assert count["batch", "error"] >= 20 and count["kernel", "error"] >= 30
    statuses = {r["detail"].split(":")[0] for r in rows if r["outcome"] == "status"}
    assert statuses <= set(STATUSES) and len(statuses) >= 2
    errors = [r["detail"] for r in rows if r["outcome"] == "error"]
    assert all("\n" not in e for e in errors)
