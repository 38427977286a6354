"""Every user mistake: one line naming what is wrong and what is valid, exit 2, nothing written."""

import errno
import os
import subprocess
import sys

import pytest

import bsrtrack
from bsrtrack.cli import main


@pytest.fixture
def cwd(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _one_line_error(capsys, argv, fragment, cwd):
    before = sorted(p.name for p in cwd.iterdir())
    code = main(argv)
    out, err = capsys.readouterr()
    assert code == 2, (out, err)
    # A first run after installing may say that numba compiles: a note, not the error.
    lines = [ln for ln in err.strip().splitlines()
             if not ln.startswith("compiling the numba kernels")]
    assert len(lines) == 1 and lines[0].startswith("bsrtrack: error: "), err
    assert fragment in lines[0], lines[0]
    assert "Traceback" not in err
    assert sorted(p.name for p in cwd.iterdir()) == before, "an error wrote files"
    return lines[0]


RUN = ["run", "paper-circle", "--no-figures"]


@pytest.mark.parametrize("extra,fragment", [
    (["--set", "trajectory.kind=[1]"], "trajectory.kind must be one of 'straight'"),
    (["--set", "trajectory.center=[1]"], "trajectory.center must be [x, y] (2 numbers)"),
    (["--set", "trajectory.center=[1e308, 0]"], "trajectory.center must be finite and within"),
    (["--seed", "18446744073709551616"], "simulation.seed must be an integer from 0 to 9223372036854775807"),
    (["--seed", "-1"], "simulation.seed must be an integer from 0 to"),
    (["--set", f"name=\"{'a' * 300}\""], "name must be 1 to 100 printable characters"),
    (["--set", 'name="a\\u0000b"'], "name must be 1 to 100 printable characters"),
    (["--set", "simulation.duration=1e12"], "at most 2147483647 control periods"),
    (["--set", "simulation.duration=1e7"], "needs 249.6 GiB for its trace"),
    (["--set", "trajectory={kind='waypoints', points=[[0, 0], [1e308, 0]]}"],
     "trajectory.points must be finite and within +-1e+06 m"),
    (["--set", "trajectory={kind='waypoints', points=[[0, 0], [1, 0, 3], [0, 1]]}"],
     "trajectory.points must be at least two [x, y] pairs"),
    (["--dpi", "0"], "--dpi must be between 10 and 2400"),
    (["--format", "jpg"], "invalid choice: 'jpg'"),
])
def test_run_mistakes(capsys, cwd, extra, fragment):
    _one_line_error(capsys, RUN + extra, fragment, cwd)


def test_scenario_file_not_utf8(capsys, cwd):
    (cwd / "latin1.toml").write_bytes("name = \"caf\xe9\"\n".encode("latin-1"))
    _one_line_error(capsys, ["run", "latin1.toml"], "is not UTF-8 text", cwd)


@pytest.mark.parametrize("text,fragment", [
    ("t,x,y\n0,0,0\n1,1\n2,2,2\n", "line 3 has 2 values, the header 3"),
    ("t,x,y\n0,0,0\n1,1e308,0\n2,-1e308,2\n", "x and y must be finite and within +-1e+06 m"),
    ("t,x,y\n0,0,0\n1e300,1,0\n", "times within +-1e9 s"),
])
def test_csv_trajectory_mistakes(capsys, cwd, text, fragment):
    (cwd / "ref.csv").write_text(text)
    (cwd / "s.toml").write_text('[trajectory]\nkind = "csv"\npath = "ref.csv"\n')
    _one_line_error(capsys, ["run", "s.toml"], fragment, cwd)


@pytest.mark.parametrize("value", ["nan", "inf", "0", "-3"])
def test_animate_fps(capsys, cwd, value):
    _one_line_error(capsys, ["animate", "paper-circle", "--fps", value],
                    "--fps must be a number in (0, 10000]", cwd)


def test_out_below_a_file(capsys, cwd):
    (cwd / "notes.txt").write_text("x")
    _one_line_error(capsys, RUN + ["--out", "notes.txt/sub"], "notes.txt is a file, not a folder",
                    cwd)
    _one_line_error(capsys, RUN + ["--out", "notes.txt"], "--out notes.txt is a file", cwd)


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes through read-only permissions")
def test_out_read_only_folder(capsys, cwd):
    ro = cwd / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        _one_line_error(capsys, RUN + ["--out", "ro/res"], "Permission denied", cwd)
    finally:
        ro.chmod(0o700)


@pytest.mark.parametrize("err,fragment", [(errno.EROFS, "Read-only file system"),
                                          (errno.ENOSPC, "No space left on device")])
def test_out_read_only_or_full_file_system(capsys, cwd, monkeypatch, err, fragment):
    """The file system refuses the trace half-way: one line, and no staging left behind."""
    import bsrtrack.results

    def refuse(path, res, progress=True):
        path.write_bytes(b"partial")
        raise OSError(err, os.strerror(err), str(path))
    monkeypatch.setattr(bsrtrack.results, "write_trace", refuse)
    line = _one_line_error(capsys, RUN + ["--out", "res"], fragment, cwd)
    assert "cannot write results to res" in line


def test_name_is_a_label_never_a_path(capsys, cwd):
    assert main(RUN + ["--set", 'name="../../x"', "--set", "simulation.duration=40", "--set", "simulation.steady_window=10"]) == 0
    capsys.readouterr()
    assert [p.name for p in cwd.iterdir()] == ["bsrtrack-results"]
    assert (cwd / "bsrtrack-results" / "x" / "latest" / "summary.json").is_file()
    res = bsrtrack.load_results(cwd / "bsrtrack-results" / "x" / "latest")
    assert res.scenario.name == "../../x"  # kept as written, as a label


def test_existing_results_refused_without_overwrite(capsys, cwd):
    assert main(RUN + ["--out", "res", "--set", "simulation.duration=40", "--set", "simulation.steady_window=10"]) == 0
    capsys.readouterr()
    _one_line_error(capsys, RUN + ["--out", "res"], "res already holds results; pass --overwrite",
                    cwd)


def test_subprocess_errors_have_no_traceback(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "bsrtrack", "run", "paper-circle", "--seed",
                           "18446744073709551616"], capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "bsrtrack: error: simulation.seed must be an integer from 0 to 9223372036854775807, "
        "got 18446744073709551616"]
    assert list(tmp_path.iterdir()) == []


def test_api_seeds_out_of_range():
    with pytest.raises(bsrtrack.ConfigError, match="seed must be an integer from 0 to"):
        bsrtrack.simulate("paper-circle", seed=2**64, record_every=0)
    with pytest.raises(bsrtrack.ConfigError, match="seeds must be"):
        bsrtrack.simulate_batch("paper-circle", [2**64])
