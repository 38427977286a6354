"""Identification against plants kept secret: the check behind the accuracy claims.

`secret_plants` draws plants with every parameter of Table I scaled by a
factor from U[low, high]; `simulated_log` flies an excitation plan on one
of them with ``simulate`` (the camera and random forces of the caller's
choice) and writes the camera's poses and the commanded forces as a CSV
log; `evaluate` identifies every log and compares with the truth.
"""

import time

import numpy as np

__all__ = ["secret_plants", "secret_scenario", "simulated_log", "evaluate", "summarize"]

#: The evaluation's camera: 3 mm / 3 mm / 5 mrad noise, two samples late.
CAMERA = {"noise": [0.003, 0.003, 0.005], "latency": 2}


def secret_plants(nominal, n, seed, low=0.5, high=1.5):
    """``n`` plants (rows of ``[m11, m22, m33, d11, d22, d33]``): ``nominal`` times U[low, high]."""
    rng = np.random.default_rng(seed)
    return np.asarray(nominal, dtype=float) * rng.uniform(low, high, (n, 6))


def secret_scenario(plan_scenario, plant, camera=CAMERA, seed=0):
    """``plan_scenario`` with ``plant`` (6 numbers), ``camera`` and disturbance ``seed``."""
    from ..scenario import scenario_from_dict
    from .fit import PARAMS
    d = plan_scenario.to_dict()
    d["plant"] = dict(zip(PARAMS, map(float, plant), strict=True))
    d["camera"] = {**d["camera"], **camera}
    d["simulation"]["seed"] = int(seed)
    return scenario_from_dict(d)


def simulated_log(scenario, path):
    """Simulate ``scenario`` and write its log (camera poses, commanded forces) as CSV."""
    from ..io import atomic_write_text
    from ..simulation import simulate
    res = simulate(scenario, progress=None)
    cols = [res[k] for k in ("t", "x_meas", "y_meas", "psi_meas", "f1", "f2", "f3", "f4")]
    rows = np.column_stack(cols)
    text = "t,x,y,psi,f1,f2,f3,f4\n" + "\n".join(",".join(repr(float(v)) for v in r)
                                                 for r in rows) + "\n"
    atomic_write_text(path, text)
    return res


def evaluate(plan_scenario, plants, folder, prior, *, seed=0, camera=CAMERA, latency=None,
             segment=10.0, progress=None):
    """Identify each secret plant from its simulated log; per-plant errors and coverage.

    Returns
    -------
    list of dict
        Per plant: ``truth``, ``estimate``, ``rel_error``, ``ci95``, ``covered``,
        ``latency``, ``seconds`` (identification only).
    """
    from pathlib import Path

    from .fit import PARAMS
    from .identify import identify
    folder = Path(folder)
    out = []
    for i, plant in enumerate(plants):
        sc = secret_scenario(plan_scenario, plant, camera, seed=seed + i)
        log = folder / f"plant{i:02d}.csv"
        simulated_log(sc, log)
        t0 = time.perf_counter()
        r = identify([str(log)], prior, segment=segment, latency=latency, figures=False,
                     progress=lambda s: None)
        sec = time.perf_counter() - t0
        est = np.array([r["estimates"][n]["value"] for n in PARAMS])
        ci = np.array([r["estimates"][n]["ci95"] for n in PARAMS])
        row = {"truth": plant.tolist(), "estimate": est.tolist(),
               "rel_error": (est / plant - 1).tolist(), "ci95": ci.tolist(),
               "covered": ((ci[:, 0] <= plant) & (plant <= ci[:, 1])).tolist(),
               "latency": r["latency_samples"], "seconds": sec, "cpu_seconds": r["cpu_seconds"],
               "validation_rms_xy": r.get("validation", {}).get("rms_xy")}
        out.append(row)
        if progress:
            errs = " ".join(f"{n} {100 * e:+.1f}%" for n, e in zip(PARAMS, row["rel_error"],
                                                                    strict=True))
            progress(f"plant {i}: {errs}; covered {sum(row['covered'])}/6, latency "
                     f"{row['latency']}, {sec:.1f} s")
    return out


def summarize(rows):
    """Median and worst relative error per parameter, counts within 5% and 10%, coverage."""
    from .fit import PARAMS
    err = np.abs(np.array([r["rel_error"] for r in rows]))
    cov = np.array([r["covered"] for r in rows])
    return {
        "plants": len(rows),
        "per_parameter": {n: {"median_abs_error": float(np.median(err[:, i])),
                              "max_abs_error": float(np.max(err[:, i])),
                              "within_5pct": int(np.sum(err[:, i] <= 0.05)),
                              "within_10pct": int(np.sum(err[:, i] <= 0.10)),
                              "coverage": float(np.mean(cov[:, i]))}
                          for i, n in enumerate(PARAMS)},
        "coverage": float(np.mean(cov)),
        "latency_found": [r["latency"] for r in rows],
        "seconds": {"median": float(np.median([r["seconds"] for r in rows])),
                    "max": float(np.max([r["seconds"] for r in rows]))},
        "cpu_seconds": {"median": float(np.median([r["cpu_seconds"] for r in rows])),
                        "max": float(np.max([r["cpu_seconds"] for r in rows]))},
    }
