"""The workflow against the real loop: excite, fly with serve against a sitl running a
plant the test keeps secret, identify from both logs."""

import json
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("pymavlink")
pytest.importorskip("mcap")

from bsrtrack.cli import main  # noqa: E402
from bsrtrack.deploy.loopback import _wait_for, free_udp_port  # noqa: E402
from bsrtrack.ident.fit import PARAMS  # noqa: E402

SECRET = {"m11": 5.1, "m22": 3.1, "m33": 4.9, "d11": 0.17, "d22": 6.3, "d33": 0.3}


@pytest.mark.timeout(400)
def test_excite_serve_sitl_identify(tmp_path, capsys):
    plan = tmp_path / "PLAN.toml"
    assert main(["excite", "tuned-adrc-plus", "--out", str(plan), "--duration", "60"]) == 0
    port = free_udp_port()
    scale = ["--time-scale", "3", "--overwrite"]
    serve_cmd = [sys.executable, "-m", "bsrtrack", "serve", str(plan), *scale,
                 "--link", f"udpin:127.0.0.1:{port}", "--log", str(tmp_path / "serve.mcap"),
                 "--idle-stop", "5"]
    # The plant side alone knows the plant; its camera is noisy and two samples late.
    secret = [a for k, v in SECRET.items() for a in ("--set", f"plant.{k}={v}")]
    secret += ["--set", "camera.noise=[0.003, 0.003, 0.005]", "--set", "camera.latency=2"]
    sitl_cmd = [sys.executable, "-m", "bsrtrack", "sitl", str(plan), *scale, *secret,
                "--link", f"udpout:127.0.0.1:{port}", "--log", str(tmp_path / "sitl.mcap")]
    with open(tmp_path / "serve.out", "w") as so:
        serve = subprocess.Popen(serve_cmd, stdout=so, stderr=subprocess.STDOUT)
        try:
            _wait_for(tmp_path / "serve.out", "listening on", serve, 240.0)
            sitl = subprocess.run(sitl_cmd, capture_output=True, text=True, timeout=300)
            serve.wait(timeout=60)
        finally:
            if serve.poll() is None:
                serve.kill()
                serve.wait()
    assert sitl.returncode in (0, 3), sitl.stdout + sitl.stderr
    truth = np.array([SECRET[n] for n in PARAMS])
    out = tmp_path / "ident"
    rc = main(["identify", str(tmp_path / "sitl.mcap"), "--scenario", str(plan), "--out",
               str(out), "--holdout", "0", "--no-figures"])
    assert rc == 0, capsys.readouterr().err
    res = json.loads((out / "identification.json").read_text())
    est = np.array([res["estimates"][n]["value"] for n in PARAMS])
    err = dict(zip(PARAMS, est / truth - 1, strict=True))
    print(err, res["latency_samples"])
    # 60 s of flight: surge and yaw inertia, sway and yaw damping to 5%, all six to 10%
    # (measured: within 2.8%, the sway inertia the farthest).
    for name in ("m11", "m33", "d22", "d33"):
        assert abs(err[name]) < 0.05, err
    assert all(abs(e) < 0.1 for e in err.values()), err
    # serve's log holds the same poses (the forces it sent; the SITL's are those applied).
    from bsrtrack.deploy.mcaplog import read_log
    from bsrtrack.ident.logs import read_log_file
    a = read_log_file(tmp_path / "serve.mcap")
    sent = {r["stamp_us"]: r["pose"] for r in read_log(tmp_path / "sitl.mcap")["/sitl/period"]}
    assert a.kind == "serve" and len(a.t) > 2500
    got = np.array([sent[round(t * 1e6)] for t in a.t])
    assert np.allclose(a.pose, got, atol=1e-6)  # float32 on the link
