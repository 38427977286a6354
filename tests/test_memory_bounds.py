"""Memory a user can plan for: CSV loading checked and bounded, long runs estimated within
20%, serve's loop flat over a day of periods."""

import importlib.util
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from bsrtrack.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]


def _bench(name):
    spec = importlib.util.spec_from_file_location(f"bench_{name}", ROOT / "bench" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _write_csv(path, lines):
    t = np.arange(lines - 1) * 0.02
    np.savetxt(path, np.c_[t, 1.2345678901234567 * np.cos(0.01 * t),
                           1.2345678901234567 * np.sin(0.01 * t)],
               delimiter=",", header="t,x,y", comments="", fmt="%.17g")


# --- CSV trajectories --------------------------------------------------------------------

def _csv_load_peak(path):
    """Peak resident set [bytes] of loading the CSV trajectory ``path`` in a fresh
    process, over the process after its imports; and the rows it read."""
    code = textwrap.dedent(f"""
        import resource
        import scipy.interpolate  # imported before the baseline: not the file's cost
        from bsrtrack.trajectories import CsvTrajectory
        r0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        tr = CsvTrajectory(path={str(path)!r})
        r1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        print((r1 - r0) * 1024, len(tr._data[0]))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    return int(out[0]), int(out[1])


def test_csv_load_peak_is_within_its_estimate(tmp_path):
    from bsrtrack.trajectories import CSV_BYTES_PER_LINE
    path = tmp_path / "t.csv"
    _write_csv(path, 150_000)
    peak, rows = _csv_load_peak(path)
    assert rows == 149_999
    assert peak <= CSV_BYTES_PER_LINE * 150_000, peak


@pytest.mark.slow
def test_a_33_mb_csv_loads_within_its_estimate(tmp_path):
    # 600,000 lines, 34 MB: read into a list of rows and of Python floats it peaked at
    # 400 MB over the process's resident set; one preallocated array and the splines
    # through it: 205 MB.
    from bsrtrack.trajectories import CSV_BYTES_PER_LINE
    path = tmp_path / "big.csv"
    _write_csv(path, 600_000)
    assert 33e6 <= path.stat().st_size <= 35e6
    peak, rows = _csv_load_peak(path)
    assert rows == 599_999
    assert peak <= CSV_BYTES_PER_LINE * 600_000, peak  # the check's estimate covers it
    assert peak <= 250e6, peak  # 7.4 times the file, where it was 12


def test_csv_estimate_covers_the_traced_peak(tmp_path):
    import tracemalloc

    from bsrtrack.trajectories import CSV_BYTES_PER_LINE, CsvTrajectory
    path = tmp_path / "t.csv"
    _write_csv(path, 50_000)
    import scipy.interpolate  # noqa: F401  (its import is not the file's cost)
    CsvTrajectory(path=str(path))  # the first spline's own one-off allocations
    tracemalloc.start()
    CsvTrajectory(path=str(path))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    # Covered, and not by a figure so large it refuses files that fit.
    assert 0.6 * CSV_BYTES_PER_LINE * 50_000 <= peak <= CSV_BYTES_PER_LINE * 50_000, peak


def test_a_csv_too_large_for_free_memory_is_refused_before_parsing(tmp_path, monkeypatch,
                                                                   capsys):
    import bsrtrack._memory as mem
    from bsrtrack.cli import main
    from bsrtrack.trajectories import CsvTrajectory
    path = tmp_path / "ref.csv"
    _write_csv(path, 20_000)
    path.write_text(path.read_text() + "1e9,zz,0\n")  # never parsed: refused before
    monkeypatch.setattr(mem, "free_bytes", lambda: 1 << 20)
    with pytest.raises(ConfigError, match=r"^trajectory.path: '.*ref.csv' has 20,001 lines, "
                       r"reading it needs 6.7 MiB, 1.0 MiB is free: resample"):
        CsvTrajectory(path=str(path))
    (tmp_path / "s.toml").write_text('[trajectory]\nkind = "csv"\npath = "ref.csv"\n')
    monkeypatch.chdir(tmp_path)
    assert main(["run", "s.toml", "--no-figures"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("bsrtrack: error: trajectory.path: ")
    assert "has 20,001 lines" in err[0] and "is free" in err[0]
    monkeypatch.setattr(mem, "free_bytes", lambda: 64 << 30)
    with pytest.raises(ConfigError, match="non-numeric"):  # with room, it is parsed
        CsvTrajectory(path=str(path))


# --- long runs ----------------------------------------------------------------------------

@pytest.mark.parametrize("name,path", [("mission", "simulate"), ("csv", "simulate"),
                                       ("paper-circle", "cli")])
def test_run_memory_estimate_is_within_20_percent(name, path):
    # 2e5 periods (4,000 s): a shaped mission, a CSV path, and `bsrtrack run` as a whole
    # (the trace written as Parquet), each measured in a fresh process.
    r = _bench("memory").measure(name, 200_000, path)
    assert abs(r["ratio"] - 1) <= 0.2, r


@pytest.mark.slow
@pytest.mark.parametrize("path", ["simulate", "cli"])
@pytest.mark.parametrize("name", ["paper-circle", "paper-straight", "adrc-plus-circle",
                                  "tuned-adrc", "mission", "csv"])
def test_million_step_memory_estimate_is_within_20_percent(name, path):
    # The run of 1e6 periods that peaked at 1.15 GB against an estimate of 0.74 GB.
    r = _bench("memory").measure(name, 1_000_000, path)
    assert abs(r["ratio"] - 1) <= 0.2, r


# --- serve over a day ---------------------------------------------------------------------

def test_serve_loop_allocates_nothing_per_period():
    # The whole loop (link, parsing, supervisor, controller, replies) on the simulated
    # clock: Python's traced allocations after 1,000 periods do not grow over 3,000 more.
    # Per-reply lists (78 bytes a reply, 14 MB an hour) would add 230 kB.
    pytest.importorskip("pymavlink")
    code = textwrap.dedent(f"""
        import json, sys, tracemalloc
        sys.path.insert(0, {str(ROOT / "bench")!r})
        import serve_memory as S
        marks = {{}}
        def sample(k, rss):
            if k == 1000:
                tracemalloc.start()
            elif k > 1000:
                marks[k] = tracemalloc.get_traced_memory()[0]
        rec = S.soak(4000 * S.PERIOD / 3600, samples=9, on_sample=sample)
        print(json.dumps({{"marks": marks, "replies": rec["summary"]["replies"]}}))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=300).stdout
    rec = json.loads(out.strip().splitlines()[-1])
    marks = [v for _, v in sorted(rec["marks"].items(), key=lambda kv: int(kv[0]))]
    assert rec["replies"] >= 4000 and len(marks) >= 5
    assert max(marks) - marks[0] < 20_000, marks


@pytest.mark.slow
@pytest.mark.timeout(7200)
def test_serve_resident_set_is_flat_over_four_hours():
    # 720,000 periods (4 h at 50 Hz) in a fresh process: the RSS growth after the first
    # half hour, a least-squares slope over 49 samples, is under 100 kB an hour
    # (2.4 MB a day) with 95% confidence.
    pytest.importorskip("pymavlink")
    out = subprocess.run([sys.executable, str(ROOT / "bench" / "serve_memory.py"), "--hours",
                          "4", "--samples", "49", "--warmup", "0.5"], capture_output=True,
                         text=True, check=True).stdout
    rec = json.loads(out)
    assert rec["summary"]["replies"] >= 720_000
    assert rec["growth_ci95"][1] < 100e3, rec


def test_mixed_line_endings_read_every_row(tmp_path):
    # The array is sized from the larger count of \r and \n; a file mixing lone ones has
    # more rows than either, and grows it.
    from bsrtrack.trajectories import CsvTrajectory
    path = tmp_path / "mixed.csv"
    path.write_bytes(b"t,x,y\r0,0,0\n1,1,1\r2,2,2\n3,3,3")
    assert CsvTrajectory(path=str(path))._data[0][:, 0].tolist() == [0.0, 1.0, 2.0, 3.0]
