"""Run ``bsrtrack serve`` and ``bsrtrack sitl`` against each other on 127.0.0.1.

Used by the tests and the soak benchmark: two processes, as on a robot,
on one clock (``--time-scale``), with their logs and summaries in one folder.
"""

import socket
import subprocess
import sys
import time
from pathlib import Path

__all__ = ["free_udp_port", "run_loopback"]


def free_udp_port():
    """A UDP port on 127.0.0.1 that nothing is bound to right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for(path, text, proc, timeout):
    """Wait until ``proc`` has written ``text`` to ``path`` (it is ready)."""
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if path.exists() and text in path.read_text():
            return
        if proc.poll() is not None:
            raise RuntimeError(f"serve exited early: {path.read_text()}")
        time.sleep(0.05)
    raise RuntimeError(f"serve not ready after {timeout} s: {path.read_text()}")


def run_loopback(scenario, out, *, overrides=(), time_scale=1.0, sitl_args=(), serve_args=(),
                 timeout=None, port=None):
    """Run one serve/sitl pair to the end of the scenario.

    Parameters
    ----------
    scenario : str
        Scenario name or TOML path.
    out : str or Path
        Folder for ``serve.mcap``, ``sitl.mcap``, ``serve.json``, ``sitl.json``
        and the two processes' output (``serve.out``, ``sitl.out``).
    overrides : sequence of str
        ``--set`` values for both.
    sitl_args, serve_args : sequence of str
        Extra options (faults, failsafe options).
    timeout : float, optional
        Wall seconds before both are killed (default: twice the scenario's
        wall duration plus 60 s).
    port : int, optional
        UDP port serve listens on (default: a free one).

    Returns
    -------
    dict
        ``serve`` and ``sitl`` summaries, the paths, and both return codes.
    """
    from ..scenario import load_scenario
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sc = load_scenario(scenario, list(overrides))
    wall = sc.simulation.duration / time_scale
    timeout = timeout or 2 * wall + 60
    port = port or free_udp_port()
    sets = [a for o in overrides for a in ("--set", o)]
    common = [scenario, *sets, "--time-scale", repr(float(time_scale)), "--overwrite"]
    serve_cmd = [sys.executable, "-m", "bsrtrack", "serve", *common,
                 "--link", f"udpin:127.0.0.1:{port}", "--log", str(out / "serve.mcap"),
                 "--summary", str(out / "serve.json"), "--idle-stop", "5", *serve_args]
    sitl_cmd = [sys.executable, "-m", "bsrtrack", "sitl", *common,
                "--link", f"udpout:127.0.0.1:{port}", "--log", str(out / "sitl.mcap"),
                "--summary", str(out / "sitl.json"), *sitl_args]
    with open(out / "serve.out", "w") as so, open(out / "sitl.out", "w") as to:
        serve = subprocess.Popen(serve_cmd, stdout=so, stderr=subprocess.STDOUT)
        try:
            _wait_for(out / "serve.out", "listening on", serve, 60.0)
            sitl = subprocess.run(sitl_cmd, stdout=to, stderr=subprocess.STDOUT, timeout=timeout)
            rc_serve = serve.wait(timeout=60)
        finally:
            if serve.poll() is None:
                serve.kill()
                serve.wait()
    result = {"rc_serve": rc_serve, "rc_sitl": sitl.returncode, "out": str(out),
              "serve_log": str(out / "serve.mcap"), "sitl_log": str(out / "sitl.mcap")}
    for name in ("serve", "sitl"):
        path = out / f"{name}.json"
        from ..io import json_loads
        result[name] = json_loads(path.read_text()) if path.exists() else None
    return result
