"""Why ADRC+ lost sinusoids and figure-eights under random mismatch, and what fixed it.

Runs the protocol's ADRC+ (tuned preset) on a design path (default
``sinusoid-0.3``) under the protocol's random-mismatch draws (every plant
parameter x U[0.5, 1.5], drawn start poses; ``P.draws(n)``, seed 12345)
without the yaw braking curve and the yaw acceleration feed-forward (ADRC+
before them), then prints

- which plant factors the lost draws have (mean factor, lost against all);
- the yaw moment the path needs on each draw, ``m33 r_r' + d33 r_r +
  (m22 - m11) u v`` with the quasi-static sway ``v = -m11 u r_r / d22``,
  against the 0.11 N m the propellers have (lost and kept draws);
- for the first lost draws, over the final 30 s: the heading's swing about
  the path heading against the path heading's own swing, the yaw rate, the
  time the allocator saturates, the surge speed, the yaw ESO's disturbance;

and the same draws with the shipped defaults.  Usage:
``python studies/adrc_curve_losses.py [path] [n_draws]``.
"""

import dataclasses
import sys

import numpy as np

from bsrtrack import simulate_batch
from bsrtrack.experiments import protocol as P
from bsrtrack.model import BSRParams

BEFORE = {"yaw_brake": 0.0, "yaw_accel_feedforward": False}


def run(path, n, kw, keep="metrics"):
    ctrl = dataclasses.replace(P.controllers()["adrc-plus"], **kw)
    traj = {**P.DESIGN, **P.HELD_OUT}[path]
    sc = P.base_scenario(path, traj, "mismatch", ctrl)
    d, idx = P.draws(n), np.arange(n)
    b = simulate_batch(sc, idx, P.cell_overrides(sc, path, "mismatch", d, idx), keep=keep,
                       decimate=5, progress=None)
    lost = ~P.completed(b.status) | ~(b.metrics["ed_ss"] <= P.LOST)
    return b, lost, d, traj


def needed_moment(traj, factors):
    """Largest yaw moment [N m] the path needs on each draw (see the module docstring)."""
    t = np.arange(0.0, P.DURATION, 0.02)
    tab = traj.table(t)
    speed, rr = np.hypot(tab[:, 2], tab[:, 3]), tab[:, 7]
    rdot = np.gradient(rr, t)
    nom = BSRParams()
    m11, m22, m33, d11, d22, d33 = (factors[:, j:j + 1] * getattr(nom, f)
                                    for j, f in enumerate(P.PLANT_FIELDS))
    v = -m11 * speed * rr / d22
    return np.max(np.abs(m33 * rdot + d33 * rr + (m22 - m11) * speed * v), axis=1)


def main(path="sinusoid-0.3", n=1000):
    b, lost, d, traj = run(path, n, BEFORE)
    f = d["factors"]
    print(f"{path}, {n} mismatch draws, without braking curve and yaw acceleration "
          f"feed-forward: lost {lost.sum()} ({100 * lost.mean():.1f}%)")
    print("  mean factor of the lost draws (all draws): " + ", ".join(
        f"{name} {f[lost, j].mean():.2f} ({f[:, j].mean():.2f})"
        for j, name in enumerate(P.PLANT_FIELDS)))
    need = needed_moment(traj, f) / 0.11
    print(f"  yaw moment the path needs / 0.11 N m: lost draws median {np.median(need[lost]):.2f} "
          f"(max {need[lost].max():.2f}), kept draws median {np.median(need[~lost]):.2f} "
          f"(max {need[~lost].max():.2f})")
    ids = np.flatnonzero(lost)[:3]
    _explain(path, n, ids)
    after = run(path, n, {})[1]
    print(f"with the shipped defaults (yaw_brake, yaw_accel_feedforward): lost {after.sum()} "
          f"({100 * after.mean():.1f}%); the draws above: "
          + ", ".join(f"{i} {'lost' if after[i] else 'kept'}" for i in ids))


def _explain(path, n, ids):
    ctrl = dataclasses.replace(P.controllers()["adrc-plus"], **BEFORE)
    traj = {**P.DESIGN, **P.HELD_OUT}[path]
    sc = P.base_scenario(path, traj, "mismatch", ctrl)
    d = P.draws(n)
    b = simulate_batch(sc, ids, P.cell_overrides(sc, path, "mismatch", d, ids),
                       keep="decimated", decimate=5, progress=None)
    names = list(b.names)
    last = int(P.WINDOW / (5 * 0.02))
    for j, i in enumerate(ids):
        tr = b.traces[j, -last:]

        def col(c, tr=tr):
            return tr[:, names.index(c)]

        dev = np.unwrap(col("psi")) - np.unwrap(col("psi_r"))
        psi_r = np.unwrap(col("psi_r"))
        print(f"  draw {i}: factors " + " ".join(
            f"{k} {v:.2f}" for k, v in zip(P.PLANT_FIELDS, d["factors"][i], strict=True)))
        print(f"    final 30 s: heading swings +-{np.ptp(np.unwrap(col('psi'))) / 2:.2f} rad "
              f"(path heading +-{np.ptp(psi_r) / 2:.2f} rad, heading minus path heading up to "
              f"{np.max(np.abs(dev)):.2f} rad); |r| up to {np.max(np.abs(col('r'))):.3f} rad/s "
              f"(path {np.max(np.abs(traj.table(np.arange(0, 150, 0.1))[:, 7])):.3f})")
        print(f"    allocator saturated {100 * np.mean(col('scale') < 1):.0f}% of the time, "
              f"yaw moment asked up to {np.max(np.abs(col('tau_r_dem'))):.2f} N m; surge speed "
              f"{col('u').min():.2f}..{col('u').max():.2f} m/s (reference "
              f"{np.hypot(col('vxr'), col('vyr')).mean():.2f}); yaw ESO disturbance "
              f"{col('eso_psi3').min():+.3f}..{col('eso_psi3').max():+.3f} rad/s^2; "
              f"e_d {b.metrics['ed_ss'][j]:.2f} m")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "sinusoid-0.3",
         int(sys.argv[2]) if len(sys.argv) > 2 else 1000)
