"""``check_controller``: a self-test anyone can run on a controller.

In the spirit of Gymnasium's ``check_env``: the controller must give finite
propeller forces within the allocator's bounds on every step, the same run
twice for the same seed (after ``reset``), and survive a short closed loop
without raising and without the plant diverging.  Every controller, configs
of compiled ones included, runs through the loop driven from Python
(``bsrtrack.simulation.run_python_loop``), the path a controller written in
Python takes.
"""

import dataclasses

import numpy as np

from .errors import BsrtrackError
from .scenario import Scenario, load_scenario
from .simulation import simulate
from .status import Outcome, RunStatus

__all__ = ["check_controller", "controller_step_time", "ControllerCheckError"]


class ControllerCheckError(BsrtrackError, AssertionError):
    """A controller failed `check_controller`; the message says which check."""


def check_controller(controller, scenario="paper-circle-los", duration=20.0, seed=3):
    """Check a controller on a short closed loop; returns a summary dict.

    Parameters
    ----------
    controller : config or object
        A controller config (``ADRCConfig``, ``PIDConfig``, ``SMCConfig``,
        ``NMPCConfig``) or an object with ``reset(pose, reference)`` and
        ``step(t, pose, reference) -> forces``.
    scenario : Scenario or str
        Where to run it (its thrusters give the bounds).
    duration : float
        Simulated time [s].
    seed : int

    Raises
    ------
    ControllerCheckError
        Naming the failed check.
    """
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    sc = dataclasses.replace(sc, simulation=dataclasses.replace(sc.simulation, duration=duration))
    runs = []
    for _ in range(2):
        if hasattr(controller, "make"):
            obj = controller.make(sc.thrusters, sc.simulation.period, sc.nominal_model,
                                  sc.trajectory)
        else:
            obj = controller
        res = simulate(sc, seed=seed, controller=obj, progress=None)
        runs.append(res)
    a, b = runs
    forces = np.column_stack([a[f"f{i}"] for i in range(1, 5)])
    if forces.size == 0:  # it failed at the first step: nothing recorded
        pass
    elif not np.all(np.isfinite(forces)):
        k = int(np.argmax(~np.isfinite(forces).all(axis=1)))
        raise ControllerCheckError(f"non-finite propeller force at t = {a['t'][k]:.2f} s")
    thr = sc.thrusters
    if forces.size and (forces.min() < thr.f_min - 1e-12 or forces.max() > thr.f_max + 1e-12):
        raise ControllerCheckError(
            f"forces leave [{thr.f_min}, {thr.f_max}] N: range [{forces.min():.4g}, "
            f"{forces.max():.4g}] N")
    if a.outcome == Outcome.CONTROLLER_ERROR.label:
        raise ControllerCheckError(f"the controller raised an error: {a.message}")
    if a.status == RunStatus.DIVERGED:
        raise ControllerCheckError(f"the closed loop diverged: {a.message}")
    if a.trace.shape != b.trace.shape or not np.array_equal(
            np.nan_to_num(a.trace, nan=1e300), np.nan_to_num(b.trace, nan=1e300)):
        raise ControllerCheckError("two runs with the same seed differ (not deterministic)")
    return {"steps": len(a["t"]), "ed_final": a.metrics["ed_final"],
            "force_range": (float(forces.min()), float(forces.max()))}


def controller_step_time(scenario, n=20000):
    """Median wall time [us] of the scenario's controller ``step()`` called from Python.

    Measured on the scenario's first pose and reference, after 100 calls of
    warm-up: what a 50 Hz hardware loop would pay per period.
    """
    import time
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    ctrl = sc.controller.make(sc.thrusters, sc.simulation.period, sc.nominal_model, sc.trajectory)
    row = sc.trajectory.table(np.array([0.0]))[0]
    pose = tuple(sc.initial.pose)
    ctrl.reset(pose, row)
    for _ in range(100):
        ctrl.step(0.0, pose, row)
    times = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter_ns()
        ctrl.step(0.0, pose, row)
        times[i] = time.perf_counter_ns() - t0
    return float(np.median(times)) / 1e3
