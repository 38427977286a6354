"""Excitation plans: a reference path the robot's own controller flies for identification.

``bsrtrack excite SCENARIO --out PLAN.toml`` writes a scenario whose
trajectory is a CSV path (``PLAN.csv`` beside it, kind ``"csv"``), so
``bsrtrack serve PLAN.toml`` (and ``bsrtrack sitl``, ``bsrtrack run``) fly it
closed loop with the scenario's controller, unchanged.  The path is a sum
of two sines per axis at incommensurate frequencies inside a workspace box
(`design_path`): its speed rises and falls (surge steps: m11 against d11),
its heading turns both ways at rates that sweep from slow to near the yaw
limits (yaw chirps: m33 against d33), and the turns are flown at speed, so
the Coriolis and Munk terms push the robot sideways (sway: m22, d22).

Before anything is written the plan is flown in simulation on the nominal
plant with the scenario's camera (noise, latency) and random forces, and
the predicted standard error of every parameter is computed from the
Fisher information of the output-error problem on that flight
(`bsrtrack.ident.fit.identifiability`); a parameter whose predicted
relative standard error exceeds the limit is refused by name.
"""

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError

__all__ = ["Plan", "design_path", "predict", "write_plan"]

#: Period of the speed modulation [s] and its depth (fraction of the mean rate).
_MOD_PERIOD = 100.0
_MOD_DEPTH = 0.3


@dataclass(frozen=True)
class Plan:
    """An excitation path.

    Attributes
    ----------
    box : tuple
        Workspace ``(xmin, xmax, ymin, ymax)`` [m] the path stays inside.
    duration : float
        [s].
    omega : float
        Base angular frequency [rad/s] of the sines.
    margin : float
        Distance kept from the box's walls [m].
    """

    box: tuple = (-2.0, 2.0, -2.0, 2.0)
    duration: float = 300.0
    omega: float = 0.04
    margin: float = 0.3

    def __post_init__(self):
        xmin, xmax, ymin, ymax = self.box
        if not all(math.isfinite(v) for v in self.box):
            raise ConfigError(f"--box must be 4 finite numbers XMIN XMAX YMIN YMAX, got {self.box}")
        if not (xmax - xmin > 2 * self.margin + 0.5 and ymax - ymin > 2 * self.margin + 0.5):
            raise ConfigError(f"--box {self.box} is too small: each side must exceed "
                              f"{2 * self.margin + 0.5:g} m (twice the {self.margin:g} m margin "
                              "plus 0.5 m)")
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ConfigError(f"--duration must be > 0 s, got {self.duration}")
        if not (math.isfinite(self.omega) and self.omega > 0):
            raise ConfigError(f"--omega must be > 0 rad/s, got {self.omega}")

    def centre_and_amplitude(self):
        xmin, xmax, ymin, ymax = self.box
        return ((0.5 * (xmin + xmax), 0.5 * (ymin + ymax)),
                (0.5 * (xmax - xmin) - self.margin, 0.5 * (ymax - ymin) - self.margin))


def design_path(plan, h=0.1):
    """Rows ``(t, x, y)`` of the path every ``h`` seconds (a C2 spline of them is flown).

    A figure eight (``x = cx + Ax sin phi``, ``y = cy + Ay sin 2 phi``)
    travelled at a rate ``phi' = omega (1 + depth sin(2 pi t / T))`` that
    rises and falls by ``_MOD_DEPTH`` over ``_MOD_PERIOD`` s: it turns both
    ways, its speed and turn rate sweep a range (the tips of the lobes are
    tight turns at low speed, the crossing a fast straight), and it never
    stops (the speed is at least ``omega (1 - depth) min(Ax, 2 Ay)``).
    """
    (cx, cy), (ax, ay) = plan.centre_and_amplitude()
    t = np.arange(0.0, plan.duration + h / 2, h)
    k = 2.0 * math.pi / _MOD_PERIOD
    phi = plan.omega * (t + _MOD_DEPTH / k * (1.0 - np.cos(k * t)))
    return np.column_stack([t, cx + ax * np.sin(phi), cy + ay * np.sin(2.0 * phi)])


def write_csv(path, rows):
    """The path as the ``t,x,y`` CSV that trajectory kind ``csv`` reads."""
    from ..io import atomic_write_text
    lines = ["t,x,y"] + [f"{t!r},{x!r},{y!r}" for t, x, y in rows.tolist()]
    atomic_write_text(path, "\n".join(lines) + "\n")


def plan_scenario(scenario, csv_path, plan):
    """``scenario`` flying the plan: trajectory kind csv at ``csv_path``, the plan's
    duration, the initial pose at the path's start heading along it."""
    from ..scenario import scenario_from_dict
    rows = design_path(plan)
    d = scenario.to_dict()
    d["name"] = f"excite-{scenario.name}"[:100]
    d["description"] = (f"identification excitation for {scenario.name}: "
                        f"{plan.duration:g} s in the box {list(plan.box)} (bsrtrack excite)")
    d["trajectory"] = {"kind": "csv", "path": str(csv_path)}
    d["simulation"]["duration"] = plan.duration
    d["simulation"]["steady_window"] = min(d["simulation"]["steady_window"], plan.duration)
    # The plan asks for more yaw than the thrusters give on purpose (saturated turns excite
    # the damping and the Munk coupling): reference shaping would slow it into feasibility
    # and take that excitation away.
    d["simulation"]["shaping"] = False
    heading = math.atan2(rows[1, 2] - rows[0, 2], rows[1, 1] - rows[0, 1])
    d["initial"] = {"pose": [float(rows[0, 1]), float(rows[0, 2]), heading],
                    "velocity": [0.0, 0.0, 0.0]}
    return scenario_from_dict(d)


def trace_log(result, name="simulated"):
    """A `bsrtrack.ident.logs.Log` of a simulation: what the camera delivered and the
    forces commanded each period."""
    from .logs import Log
    tr = result
    pose = np.column_stack([tr["x_meas"], tr["y_meas"], tr["psi_meas"]])
    forces = np.column_stack([tr[f"f{i}"] for i in range(1, 5)])
    return Log(name, np.asarray(tr["t"], float), pose, forces, "csv")


def predict(scenario, segment=10.0, seed=0, progress=None):
    """Fly ``scenario`` in simulation on its nominal plant and predict standard errors.

    Returns
    -------
    dict
        ``rel_se`` (relative standard error per parameter), ``bad`` (as
        `bsrtrack.ident.fit.identifiability`), ``result`` (the simulation),
        ``box_ok`` (the robot stayed in the box) and ``saturated`` (fraction of
        periods the allocator scaled the demand).
    """
    from ..simulation import simulate
    from .fit import SIGMA0, _pack, _Problem, identifiability, jacobian, prepare
    sc = scenario
    res = simulate(sc, seed=seed, progress=None)
    if res.status in ("diverged", "failed"):
        raise ConfigError(f"the excitation plan does not fly on the nominal plant: {res.message}")
    log = trace_log(res)
    data = prepare([log], sc.simulation.period, segment, sc.camera.latency)
    noise = [max(s, s0 / 5) for s, s0 in zip(sc.camera.noise, SIGMA0, strict=True)]
    # The Fisher information at the nominal plant, the segments starting from the
    # states the simulation had.
    states = np.column_stack([res[k] for k in ("x", "y", "psi", "u", "v", "r")])
    idx = np.searchsorted(res["t"], data.t[data.starts] - 1e-9)
    prob = _Problem(data, sc.thrusters.a, sc.simulation.substeps, noise, states=states[idx])
    jac, _ = jacobian(prob, _pack(sc.plant.as_array(), None))
    rel, _, bad = identifiability(jac)
    return {"rel_se": rel, "bad": bad, "result": res, "noise": noise,
            "saturated": float(np.mean(np.asarray(res["scale"]) < 1.0))}


def write_plan(scenario, out, plan, segment=10.0, seed=0, progress=print, overwrite=False):
    """Design, check and write ``out`` (PLAN.toml) and its CSV path; returns the prediction.

    Raises
    ------
    ConfigError
        ``out`` exists (without ``overwrite``), the flight on the nominal
        plant diverges or leaves the box.
    NotIdentifiable
        A parameter's predicted relative standard error exceeds the limit.
    """
    from pathlib import Path

    from ..io import atomic_write_text
    from ..trajectories import check_feasible
    from .fit import PARAMS, refuse
    out = Path(out)
    if out.suffix != ".toml":
        raise ConfigError(f"--out {out} must end in .toml")
    csv_path = out.with_suffix(".csv")
    for p in (out, csv_path):
        if p.exists() and not overwrite:
            raise ConfigError(f"{p} exists; pass --overwrite or choose another --out")
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        tmp_csv = Path(tmp) / csv_path.name
        write_csv(tmp_csv, design_path(plan))
        sc = plan_scenario(scenario, tmp_csv, plan)
        # The tips of the lobes ask for more yaw than the robot has: the controller
        # saturates there, which identification tolerates (the forces are logged as
        # applied, inside the thrust limits); tracking is what the box check judges.
        ok, msg = check_feasible(sc.trajectory, plan.duration, sc.nominal_model, sc.thrusters)
        if not ok:
            progress(f"note: {msg} (the allocator saturates there)")
        pred = predict(sc, segment=segment, seed=seed)
    res = pred["result"]
    xmin, xmax, ymin, ymax = plan.box
    xs, ys = np.asarray(res["x"]), np.asarray(res["y"])
    if xs.min() < xmin or xs.max() > xmax or ys.min() < ymin or ys.max() > ymax:
        raise ConfigError(f"flown on the nominal plant the robot leaves the box {list(plan.box)}"
                          f" (x in [{xs.min():.2f}, {xs.max():.2f}], y in [{ys.min():.2f}, "
                          f"{ys.max():.2f}] m); enlarge --box or --margin")
    lines = [f"predicted standard errors ({plan.duration:g} s, camera noise "
             f"{pred['noise'][0]:g} m / {pred['noise'][2]:g} rad, segments of {segment:g} s):"]
    nominal = scenario.plant.as_array()
    for name, v, r in zip(PARAMS, nominal, pred["rel_se"], strict=True):
        lines.append(f"  {name}: {v:.6g} +- {v * r:.3g} ({100 * r:.2f}%)")
    lines.append(f"  saturated periods: {100 * pred['saturated']:.1f}%; flight box x "
                 f"[{xs.min():.2f}, {xs.max():.2f}] y [{ys.min():.2f}, {ys.max():.2f}] m")
    for line in lines:
        progress(line)
    refuse(pred["bad"], hint="lengthen --duration or enlarge the --box")
    header = "\n".join(f"# {line}" for line in [
        "Excitation plan written by bsrtrack excite: fly it with bsrtrack serve (or sitl/run),",
        f"then identify the log with bsrtrack identify LOG --scenario {out.name}.", *lines]) + "\n"
    from .._toml import dumps
    from ..scenario import load_scenario
    d = sc.to_dict()
    d["trajectory"]["path"] = csv_path.name  # read beside the plan
    write_csv(csv_path, design_path(plan))
    atomic_write_text(out, header + dumps(d))
    load_scenario(out)  # what was written reads back as a scenario
    return pred
