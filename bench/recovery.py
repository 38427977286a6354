"""Recovery after an outage: the true e_d in the 10 s after a 0.5 s blackout and a 5 s
heartbeat gap, with ``on_recovery = "resume"`` and ``"hold"``, against an undisturbed run.

    python bench/recovery.py [--time-scale 4]

``adrc-plus-circle`` started on the circle, 41 s, the outage at 25 s; serve and the
SITL on 127.0.0.1 (`bsrtrack.deploy.loopback`).  Prints, per mode and outage, the
maximum and mean true e_d [m] over the 10 s of reference after the recovery, the
outage's drift (the error at the first tracked reply beyond the undisturbed run's) and
the undisturbed run's maximum over the same window (the helpers of
tests/test_deploy_loopback.py).
"""

import argparse
import sys
import tempfile
from pathlib import Path


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--time-scale", type=float, default=4.0)
    args = p.parse_args(argv)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    import test_deploy_loopback as T

    from bsrtrack.deploy.loopback import run_loopback
    out = Path(tempfile.mkdtemp(prefix="bsrtrack-recovery-"))
    clean = T._after_recovery(run_loopback("adrc-plus-circle", out / "clean",
                                           overrides=T.RECOVER, time_scale=args.time_scale),
                              None)
    for mode in ("resume", "hold"):
        for name, (sitl_args, cause) in T.OUTAGES.items():
            r = run_loopback("adrc-plus-circle", out / f"{mode}-{name}", overrides=T.RECOVER,
                             time_scale=args.time_scale, sitl_args=sitl_args,
                             serve_args=["--failsafe", f"on_recovery={mode}"])
            worst, mean, drift, base = T._after_recovery(r, cause, clean)
            print(f"{mode:6s} {name:13s} max {worst * 1e3:7.1f} mm  mean {mean * 1e3:6.1f} mm  "
                  f"drift {drift * 1e3:6.1f} mm  undisturbed max {base * 1e3:5.1f} mm",
                  flush=True)


if __name__ == "__main__":
    main()
