"""Why ADRC+ without surge shaping loses a tight circle under random mismatch.

Runs ADRC+ with the surge gate and speed margin off (its first version) on the
R = 0.5 m circle at 0.1 m/s under 1,000 random-mismatch draws (every plant
parameter x U[0.5, 1.5]; the paper's start pose), then prints, for the first
lost draws, the quantities of the mechanism over the final 60 s: allocator
saturation, yaw moment asked and delivered, the Munk moment -(m22 - m11) u v,
surge speed against the reference, yaw rate against the rate the circle needs,
and the yaw ESO's disturbance estimate.  Then the same draws with the shaping
on.  Usage: ``python studies/adrc_plus_losses.py [n_draws]``.
"""

import sys

import numpy as np

import bsrtrack as bt
from bsrtrack.experiments.adrc_plus import mismatch_overrides

SETS = ["trajectory.radius=0.5", "trajectory.omega=0.2"]
PLAIN = ["controller.surge_gate=0", "controller.speed_margin=0"]


def main(n=1000):
    over = mismatch_overrides(n, seed=7)
    for label, sets in (("without surge shaping", PLAIN), ("with surge shaping (default)", [])):
        b = bt.simulate_batch(bt.load_scenario("adrc-plus-circle", SETS + sets), n, over)
        ed = b.metrics["ed_ss"]
        lost = (b.status != "tracking") & (b.status != "lost") | ~(ed <= 0.15)
        m11, m22, d22 = (over[f"plant.{k}"] for k in ("m11", "m22", "d22"))
        line = f"{label}: lost {lost.sum()} of {n} ({100 * lost.mean():.1f}%)"
        if lost.any():
            line += (f"; of the lost, m11 > m22 in {100 * np.mean(m11[lost] > m22[lost]):.0f}% "
                     f"(all draws: {100 * np.mean(m11 > m22):.0f}%), mean d22 factor "
                     f"{np.mean(d22[lost]) / 8.0:.2f}")
        print(line)
        if label.startswith("without"):
            for i in np.flatnonzero(lost)[:3]:
                _explain(i, over, sets)


def _explain(i, over, sets):
    p = {k.split(".")[1]: float(v[i]) for k, v in over.items()}
    ov = [f"plant.{k}={v}" for k, v in p.items()]
    res = bt.simulate(bt.load_scenario("adrc-plus-circle", SETS + sets + ov), seed=i)
    tr, names = res.trace, list(res.names)
    last = slice(-3000, None)  # final 60 s

    def col(n):
        return tr[last, names.index(n)]

    u, v, r = col("u"), col("v"), col("r")
    munk = -(p["m22"] - p["m11"]) * u * v
    print(f"  draw {i}: " + ", ".join(f"{k} {v:.2f}" for k, v in p.items()))
    print(f"    saturated {100 * np.mean(col('scale') < 1):.0f}% of the time; yaw moment asked "
          f"{np.median(np.abs(col('tau_r_dem'))):.2f} N m, delivered "
          f"{np.median(np.abs(col('tau_r'))):.3f} N m (limit 0.11)")
    print(f"    Munk moment median {np.median(munk):+.3f} N m against delivered yaw moment "
          f"median {np.median(col('tau_r')):+.3f} N m")
    print(f"    surge speed median {np.median(u):.2f} m/s (reference 0.10), yaw rate median "
          f"{np.median(r):.3f} rad/s (the circle needs 0.200): turning radius "
          f"{np.median(u) / max(np.median(r), 1e-6):.1f} m for a 0.5 m circle")
    print(f"    yaw ESO disturbance estimate median {np.median(col('eso_psi3')):+.3f} rad/s^2; "
          f"final-window e_d {res.metrics['ed_ss']:.2f} m")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 1000)
