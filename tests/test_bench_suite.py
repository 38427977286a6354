"""bench/ is the benchmark suite: every script there is registered with its one entry point."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: Helpers of the suite, not benchmarks: the independent implementation and python-control's loop.
HELPERS = {"baseline", "pycontrol", "__main__"}


def test_every_bench_script_is_in_the_suite():
    import runpy
    suite = runpy.run_path(str(ROOT / "bench" / "__main__.py"))["SUITE"]
    scripts = {p.stem for p in (ROOT / "bench").glob("*.py")} - HELPERS
    assert scripts == set(suite), "bench/ holds scripts the suite does not run (or the reverse)"
    for name, (_what, args, _took) in suite.items():
        if "--out" in args:
            assert args[args.index("--out") + 1] == "BENCHMARKS.md", name


def test_the_entry_point_lists_and_refuses():
    out = subprocess.run([sys.executable, "bench"], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0 and "python bench run --out BENCHMARKS.md" in out.stdout
    bad = subprocess.run([sys.executable, "bench", "nope"], cwd=ROOT, capture_output=True,
                         text=True)
    assert bad.returncode == 2 and "unknown benchmark 'nope'" in bad.stderr
