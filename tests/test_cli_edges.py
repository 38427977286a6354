"""One line and the right exit status where the shell gets in the way: a closed pipe, a
loop of links, a name too long for the file system, --out . inside a results folder."""

import os
import subprocess
import sys

SHORT = ["--set", "simulation.duration=2", "--set", "simulation.steady_window=1",
         "--no-figures"]


def _bsrtrack(args, cwd, **kw):
    return subprocess.run([sys.executable, "-m", "bsrtrack", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=300, **kw)


def test_a_closed_pipe_keeps_the_runs_own_status(tmp_path):
    # `bsrtrack run ... | head -c 1`: the reader goes away after one byte.
    cmd = (f"{sys.executable} -m bsrtrack run paper-circle-as-printed --out r {' '.join(SHORT)}"
           " | head -c 1; exit ${PIPESTATUS[0]}")
    proc = subprocess.run(["bash", "-c", cmd], cwd=tmp_path, capture_output=True, text=True,
                          timeout=300)
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr, proc.stderr
    assert proc.returncode == 3  # lost, as without the pipe
    proc = subprocess.run(["bash", "-c", f"{sys.executable} -m bsrtrack list | head -c 1; "
                           "exit ${PIPESTATUS[0]}"], cwd=tmp_path, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0 and proc.stderr == ""


def test_links_and_long_names_are_one_line(tmp_path):
    os.symlink("loop1", tmp_path / "loop2")
    os.symlink("loop2", tmp_path / "loop1")
    os.symlink("nowhere.toml", tmp_path / "dangling.toml")
    for name, text in (("loop1", "symbolic links"), ("dangling.toml", "link to nothing"),
                       ("a" * 300 + ".toml", "File name too long")):
        proc = _bsrtrack(["run", name], tmp_path)
        err = proc.stderr.strip()
        assert proc.returncode == 2 and err.count("\n") == 0 and text in err, err


def test_out_dot_inside_a_results_folder(tmp_path):
    assert _bsrtrack(["run", "paper-circle", "--out", "res", *SHORT], tmp_path).returncode in (0, 3)
    proc = _bsrtrack(["run", "paper-circle", "--out", ".", "--overwrite", *SHORT],
                     tmp_path / "res")
    err = proc.stderr.strip()
    assert proc.returncode == 2 and err.count("\n") == 0 and "the folder you are in" in err
    assert (tmp_path / "res" / "summary.json").is_file()  # the earlier results are intact
