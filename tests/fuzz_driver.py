"""Fuzz driver: mutated scenarios and garbage arguments through the public API.

Run by tests/test_fuzz.py in a subprocess (with ``NUMBA_BOUNDSCHECK=1``, so
an out-of-bounds access in a kernel raises instead of reading garbage):

    python tests/fuzz_driver.py N SEED

Each case prints one JSON line: ``{"case", "kind", "outcome", "detail"}``
with outcome ``"status"`` (a run's status in detail), ``"error"`` (a
one-line ConfigError/InputError in detail), ``"value"`` (a public function
returned) or ``"traceback"`` (anything else: a bug).  A crash of the
interpreter ends the output early; the test counts the lines.
"""

import copy
import json
import math
import random
import sys
import traceback

import numpy as np

import bsrtrack as bt
from bsrtrack.errors import BsrtrackError
from bsrtrack.scenario import scenario_from_dict

PRESETS = ("paper-circle", "paper-straight-los", "adrc-plus-circle", "paper-circle-as-printed")
TYPES = ("adrc", "adrc-plus", "pid", "smc")  # nmpc: seconds per case, covered in test_suite
# Values of every type, extreme but valid ones included.
GARBAGE = ["false", "true", "", "1e3", True, False, [], [1.0], [1.0, 2.0, 3.0], {}, {"a": 1},
           0, -1, 1, 2, 3, 7, 2.7, 4.9, -0.0, 1e-300, 1e300, 1e308, 2**31, 2**53, 2**63 - 1,
           2**63, 2**64, -2**63, float("inf"), float("-inf"), float("nan"), 0.02, 0.5, 100.0,
           1e4, 10_000, [[0, 0], [1, 1]], ["a", "b"], [float("nan"), 0.0]]
# Valid but extreme settings, each on its own.
EXTREME = [("simulation.substeps", 10_000), ("simulation.substeps", 1),
           ("simulation.control_rate", 2000.0), ("simulation.control_rate", 1.0),
           ("simulation.duration", 0.02), ("simulation.duration", 600.0),
           ("simulation.seed", 2**63 - 1), ("simulation.steady_window", 1e6),
           ("disturbance.hold", 2**53), ("disturbance.tau_u", 1e6), ("disturbance.tau_r", 1e3),
           ("plant.m11", 1e-6), ("plant.d22", 1e9), ("plant.m33", 1e12),
           ("thrusters.f_max", 1e12), ("thrusters.a", 1e-9), ("thrusters.a", 1e3),
           ("controller.yaw.b0", -1e300), ("controller.x.wo", 1e6), ("controller.x.r0", 1e300),
           ("controller.yaw.kp", 1e300), ("controller.los_gain", 1e300),
           ("initial.pose", [1e7, -1e7, 1e5]), ("initial.velocity", [50.0, -50.0, 20.0]),
           ("camera.noise", [1e3, 1e3, 1e3]), ("camera.latency", 15), ("camera.dropout", 0.999),
           ("camera.rate", 1.0), ("propellers.time_constant", 1e9), ("propellers.fail_index", 4),
           ("propellers.deadzone", 1e9), ("disturbance.current.velocity", [1e3, -1e3]),
           ("disturbance.wave.omega", 1e9), ("disturbance.wave.amplitude", [1e6, 1e6, 1e6]),
           ("trajectory.speed", 1e6), ("trajectory.radius", 1e-9), ("trajectory.omega", 1e3)]


def leaves(d, prefix=""):
    """Dotted keys of every leaf of a nested dict."""
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            yield from leaves(v, key + ".")
        else:
            yield key


def set_key(d, key, value):
    parts = key.split(".")
    for p in parts[:-1]:
        d = d.setdefault(p, {}) if isinstance(d.get(p, {}), dict) else {}
    d[parts[-1]] = value


def delete_key(d, key):
    parts = key.split(".")
    for p in parts[:-1]:
        d = d[p]
    del d[parts[-1]]


def base(rng):
    data = bt.load_scenario(rng.choice(PRESETS)).to_dict()
    data["simulation"]["duration"] = 2.0
    return data


def mutate(rng, data):
    """One to three mutations of types, values or keys; returns a description."""
    done = []
    for _ in range(rng.choice((1, 1, 2, 3))):
        keys = list(leaves(data))
        op = rng.random()
        if op < 0.45:
            key = rng.choice(keys)
            value = copy.deepcopy(rng.choice(GARBAGE))
        elif op < 0.7:
            key, value = rng.choice(EXTREME)
        elif op < 0.8:
            key = rng.choice(keys) + rng.choice(("_typo", "", ".deeper"))
            value = 1.0
        elif op < 0.88:
            key = rng.choice(keys)
            delete_key(data, key)
            done.append(f"del {key}")
            continue
        elif op < 0.95:
            key, value = "controller.type", rng.choice(TYPES + ("mpc", 3))
        else:
            key, value = "trajectory.kind", rng.choice(
                ("circle", "figure-eight", "sinusoid", "waypoints", "spiral"))
        try:
            set_key(data, key, value)
        except (TypeError, KeyError):
            pass
        done.append(f"{key}={value!r}")
    return "; ".join(done)


def emit(case, kind, outcome, detail):
    if outcome == "error" and "\n" in detail:
        outcome, detail = "traceback", f"multi-line message: {detail}"
    print(json.dumps({"case": case, "kind": kind, "outcome": outcome, "detail": detail}),
          flush=True)


def run_scenario(case, rng):
    data = base(rng)
    what = mutate(rng, data)
    try:
        sc = scenario_from_dict(data)
        res = bt.simulate(sc, record_every=rng.choice((0, 1, 10)))
        emit(case, "scenario", "status", f"{res.status}: {what}")
        assert res.status in bt.simulation.STATUSES
    except BsrtrackError as exc:
        emit(case, "scenario", "error", f"{exc} [{what}]")
    except Exception:  # noqa: BLE001 - the point of a fuzzer
        emit(case, "scenario", "traceback", f"{what}\n{traceback.format_exc()}")


def run_batch(case, rng):
    """A per-run override must meet the same rules (and message) as the file."""
    data = base(rng)
    sc = scenario_from_dict(data)
    key = rng.choice([k for k in leaves(data) if not k.startswith(
        ("simulation", "trajectory", "name", "description", "reading", "controller.type"))])
    value = copy.deepcopy(rng.choice(GARBAGE))
    single = copy.deepcopy(data)
    set_key(single, key, value)
    try:
        want = scenario_from_dict(single)
        want_msg = None
    except BsrtrackError as exc:
        want_msg = str(exc)
    try:
        values = np.empty(2, dtype=object)
        values[0] = values[1] = value
        batch = bt.simulate_batch(sc, 2, {key: values})
        got_msg = None
        if want_msg is None and batch._scenarios[0] != want:
            raise AssertionError(f"batch built {batch._scenarios[0]} for {key}={value!r}")
        emit(case, "batch", "status", f"{batch.status[0]}: {key}={value!r}")
    except BsrtrackError as exc:
        got_msg = str(exc)
        emit(case, "batch", "error", f"{exc} [{key}={value!r}]")
    except Exception:  # noqa: BLE001
        emit(case, "batch", "traceback", f"{key}={value!r}\n{traceback.format_exc()}")
        return
    if got_msg != want_msg:
        emit(case, "batch", "traceback", f"{key}={value!r}: file says {want_msg!r}, "
                                         f"batch says {got_msg!r}")


def garbage_arg(rng):
    return copy.deepcopy(rng.choice(GARBAGE + [np.zeros(rng.randrange(0, 9)),
                                               np.full(rng.randrange(1, 9), np.nan),
                                               np.ones((2, 3)), "abc", None, object()]))


def run_kernel(case, rng):
    from bsrtrack.adrc import LinearESO, TrackingDifferentiator, fal, fal_law, fhan, pd_law
    from bsrtrack.model import rhs, rk4
    from bsrtrack.thrusters import allocate, allocate_report, wrench
    sc = bt.load_scenario("adrc-plus-circle")
    ctrl = bt.ADRCController(sc.controller, sc.thrusters)
    calls = {
        "rhs": lambda a: rhs(a[0], a[1]), "rk4": lambda a: rk4(a[0], a[1], a[2]),
        "wrench": lambda a: wrench(a[0], a[1]), "allocate": lambda a: allocate(a[0], a[1]),
        "allocate_report": lambda a: allocate_report(a[0], a[1]),
        "fhan": lambda a: fhan(*a[:4]), "fal": lambda a: fal(*a[:3]),
        "pd_law": lambda a: pd_law(*a[:4]), "fal_law": lambda a: fal_law(*a[:7]),
        "td": lambda a: TrackingDifferentiator(2.0, 0.3, 0.02).update(a[0]),
        "eso": lambda a: LinearESO(8.0, 0.24, 0.02).update(a[0], a[1]),
        "step": lambda a: ctrl.step(0.0, a[0], a[1]),
        "step_row": lambda a: ctrl.step(0.0, (0.0, 0.0, 0.0), a[0]),
    }
    name = rng.choice(sorted(calls))
    args = [garbage_arg(rng) for _ in range(7)]
    what = f"{name}({', '.join(' '.join(repr(a).split())[:40] for a in args[:3])}, ...)"
    try:
        out = calls[name](args)
        flat = np.asarray(out, dtype=float).ravel() if not isinstance(out, tuple) else \
            np.array([float(v) for v in np.ravel(out)])
        if name in ("allocate", "wrench", "step", "step_row") and not np.isfinite(flat).all():
            raise AssertionError(f"non-finite result {flat}")
        emit(case, "kernel", "value", what)
    except ValueError as exc:  # InputError, ConfigError: the contract
        if "\n" in str(exc):
            emit(case, "kernel", "traceback", f"{what}: multi-line message {exc!s}")
        else:
            emit(case, "kernel", "error", f"{type(exc).__name__}: {exc} [{what}]")
    except Exception:  # noqa: BLE001
        emit(case, "kernel", "traceback", f"{what}\n{traceback.format_exc()}")


def canary():
    """Whether the kernels were compiled with bounds checks (a short array must raise)."""
    from bsrtrack.kernels.thrust import wrench_kernel
    try:
        wrench_kernel(np.zeros(2), 0.1)
    except IndexError:
        return "boundscheck on"
    return "boundscheck OFF"


def main(n, seed):
    rng = random.Random(seed)
    np.seterr(all="ignore")
    emit(-1, "canary", "value", canary())
    for case in range(n):
        r = rng.random()
        if r < 0.6:
            run_scenario(case, rng)
        elif r < 0.8:
            run_batch(case, rng)
        else:
            run_kernel(case, rng)
    emit(n, "done", "value", str(math.nan))


if __name__ == "__main__":
    main(int(sys.argv[1]), int(sys.argv[2]))
