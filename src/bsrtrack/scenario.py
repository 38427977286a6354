"""Scenarios: everything one simulation needs, loaded from TOML files.

A scenario file has the sections ``[simulation]``, ``[plant]`` (the true
robot), ``[model]`` (what model-based controllers assume; the plant if
absent), ``[thrusters]`` (the allocator), ``[propellers]`` (their dynamics),
``[disturbance]`` (with ``[disturbance.current]``, ``[disturbance.wave]`` and
``[[disturbance.events]]``), ``[camera]``, ``[trajectory]`` (with ``kind``),
``[initial]`` and ``[controller]`` (with ``type`` and its channel tables),
each mapping onto a frozen dataclass.  Missing keys take the defaults (the paper's values); unknown
keys and bad values raise `ConfigError` naming the key.
"""

import copy
import dataclasses
import math
import os
import typing
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from ._validate import fail, finite, integer, length, positive, show
from .baselines import PIDConfig, SMCConfig
from .camera import Camera, check_camera_rate
from .config import MAX_SEED, build, coerce, parse_value, read_toml, read_toml_file, schema
from .controller import ADRCConfig, ADRCPlusConfig
from .disturbances import Disturbance, ForceEvent
from .errors import ConfigError
from .kernels import metrics as KM
from .missions import MISSION_PARTS, Mission
from .model import BSRParams
from .thrusters import Propellers, ThrusterParams
from .trajectories import TRAJECTORIES, CsvTrajectory, Straight


def _nmpc_config():
    from .nmpc import NMPCConfig
    return NMPCConfig


#: Controller types by their name in scenario files (``[controller] type``).
CONTROLLERS = {"adrc": lambda: ADRCConfig, "adrc-plus": lambda: ADRCPlusConfig,
               "pid": lambda: PIDConfig, "smc": lambda: SMCConfig, "nmpc": _nmpc_config}

__all__ = ["Scenario", "SimulationConfig", "InitialState", "load_scenario",
           "list_scenarios", "apply_overrides", "scenario_from_dict", "ScenarioEditor"]


#: Upper bounds that keep every count exact in the kernels' float64 vectors
#: and int64 arithmetic (and a run's work finite).
MAX_SUBSTEPS = 10_000
MAX_STEPS = 2**31 - 1
#: Longest scenario name (a label in titles and default folder names).
MAX_NAME = 100


@dataclass(frozen=True)
class SimulationConfig:
    """How to run: rate, length, integration, seed, metric windows and status.

    Attributes
    ----------
    duration : float
        Simulated time [s]: a whole number (at least one) of control periods.
    control_rate : float
        Controller rate [Hz]; the control period is ``1 / control_rate``.
    substeps : int
        RK4 steps of the plant per control period (1 to 10,000).
    seed : int
        Disturbance seed (0 to 2**63 - 1).
    steady_window : float
        Final part of the run the ``*_ss`` metrics average over [s]: at
        least one control period.
    lost_distance : float
        A finished run is ``"tracking"`` when e_d stays at most this over
        the steady window, ``"lost"`` when it does not [m]
        (`bsrtrack.simulation.run_status`: the one definition of lost, used
        by the status, the exit code and the protocol); the
        ``off_path_fraction`` metric is the share of the run above it.
    settle_tol : float
        Threshold of the ``settling_time`` metric (the last time e_d was
        above it) [m].
    settle_band, settle_hold : float
        The ``settle_time`` metric: the first time after which e_d stays at
        most ``settle_band`` [m] for ``settle_hold`` [s] (5 cm for 10 s);
        ``ed_max_settled`` and ``ed_p95_settled`` are over the run from then
        (`bsrtrack.kernels.metrics`).
    diverge_distance : float
        A run has diverged when the robot is farther than this from the
        reference point [m].
    diverge_speed : float
        ... or when a body velocity ``u``, ``v`` [m/s] or ``r`` [rad/s] is
        larger than this.
    shaping : bool
        Shape an infeasible trajectory before any controller sees it
        (`bsrtrack.shaping`: clothoid corners, local time-scaling), the same
        for every controller; a feasible one is used as it is.  False: the
        controllers get the path as written.
    shaping_margin : float
        Fraction of each yaw limit the shaped path may use, and the margin
        of the feasibility check that decides whether to shape (0 to 1].
    """

    duration: float = 150.0
    control_rate: float = 50.0
    substeps: int = 2
    seed: int = 0
    steady_window: float = 30.0
    lost_distance: float = KM.LOST_DISTANCE
    settle_tol: float = 0.1
    settle_band: float = KM.SETTLE_BAND
    settle_hold: float = KM.SETTLE_HOLD
    diverge_distance: float = 50.0
    diverge_speed: float = 10.0
    shaping: bool = True
    shaping_margin: float = 0.8

    def __post_init__(self):
        positive(self, "duration", "control_rate", "steady_window", "lost_distance",
                 "settle_tol", "diverge_distance", "diverge_speed", "shaping_margin",
                 "settle_band", "settle_hold")
        if self.shaping_margin > 1.0:
            fail(self, "shaping_margin", "must be in (0, 1] (a fraction of the yaw limits)",
                 self.shaping_margin)
        integer(self, "substeps", 1, MAX_SUBSTEPS)
        integer(self, "seed", 0, MAX_SEED)
        periods = self.duration * self.control_rate
        if not periods < MAX_STEPS + 0.5:  # also inf
            fail(self, "duration", f"must be at most {MAX_STEPS} control periods "
                 f"({MAX_STEPS * self.period:.6g} s)", self.duration)
        nearest = round(periods)
        if nearest < 1:
            fail(self, "duration", f"must be at least one control period ({self.period:g} s)",
                 self.duration)
        if abs(periods - nearest) > 1e-9 * nearest:
            fail(self, "duration", f"must be a whole number of control periods "
                 f"({self.period:g} s); nearest valid: {nearest * self.period:.10g}",
                 self.duration)
        if round(self.steady_window * self.control_rate) < 1:
            # An empty window has no e_d to classify (it read as "lost", e_d nan).
            fail(self, "steady_window", f"must be at least one control period ({self.period:g} s)",
                 self.steady_window)

    @property
    def period(self):
        """Control period h [s]."""
        return 1.0 / self.control_rate

    @property
    def n_steps(self):
        """Number of control periods."""
        return int(round(self.duration * self.control_rate))


@dataclass(frozen=True)
class InitialState:
    """Initial pose ``(x, y, psi)`` [m, m, rad] and body velocity ``(u, v, r)``.

    Attributes
    ----------
    pose : tuple
        ``(x, y, psi)`` at t = 0 [m, m, rad] (Section IV's start pose by default).
    velocity : tuple
        ``(u, v, r)`` at t = 0 [m/s, m/s, rad/s].
    """

    pose: tuple = (-1.0, -2.0, math.pi / 4)
    velocity: tuple = (0.0, 0.0, 0.0)

    def __post_init__(self):
        finite(self, "pose", "velocity")
        length(self, "pose", 3, "3 numbers [x, y, psi]")
        length(self, "velocity", 3, "3 numbers [u, v, r]")

    def as_array(self):
        return np.array(self.pose + self.velocity, dtype=np.float64)


@dataclass(frozen=True)
class Scenario:
    """One simulation: plant, thrusters, disturbance, camera, reference, controller, run.

    ``model`` is what model-based controllers (SMC, NMPC) assume; None means
    the true ``plant``.  Set it to study model mismatch.

    Attributes
    ----------
    name : str
        A label for titles and default results folders (never a path).
    description : str
        One line shown by ``bsrtrack list``.
    reading : str
        Which reading of the paper the scenario uses, for reports.
    """

    name: str = "custom"
    description: str = ""
    reading: str = ""
    simulation: SimulationConfig = field(default_factory=SimulationConfig)
    plant: BSRParams = field(default_factory=BSRParams)
    model: typing.Any = None
    thrusters: ThrusterParams = field(default_factory=ThrusterParams)
    propellers: Propellers = field(default_factory=Propellers)
    disturbance: Disturbance = field(default_factory=Disturbance)
    camera: Camera = field(default_factory=Camera)
    trajectory: typing.Any = field(default_factory=Straight)
    initial: InitialState = field(default_factory=InitialState)
    controller: typing.Any = field(default_factory=ADRCConfig)

    def __post_init__(self):
        # The name is a label (report titles, default folder name), never a path.
        name = self.name
        if not isinstance(name, str) or not 1 <= len(name) <= MAX_NAME or not name.isprintable():
            raise ConfigError(f"name must be 1 to {MAX_NAME} printable characters, got "
                              f"{show(name, 40)}")
        # Rules that tie sections together (the sections check themselves).
        # Messages name full key paths: they are not rewritten.
        check_camera_rate(self.camera.rate, self.simulation.control_rate)
        from .trajectories import check_finite_reference
        check_finite_reference(self.trajectory, self.simulation.duration)

    @property
    def nominal_model(self):
        """The plant parameters the controller assumes."""
        return self.model if self.model is not None else self.plant

    def to_dict(self):
        """Plain nested dict (trajectory ``kind``, controller ``type``), TOML/JSON-ready."""
        out = {f.name: _plain(getattr(self, f.name)) for f in dataclasses.fields(self)}
        out["trajectory"] = _tagged_trajectory(self.trajectory, out["trajectory"])
        ctype = next(k for k, cls in CONTROLLERS.items() if type(self.controller) is cls())
        out["controller"] = {"type": ctype, **out["controller"]}
        if out["model"] is None:
            del out["model"]
        return out

    def to_toml(self):
        """The fully resolved scenario as TOML text that `load_scenario` reads back
        to an equal scenario (floats written to the last bit)."""
        from ._toml import dumps
        return dumps(self.to_dict())


def _tagged_trajectory(traj, plain):
    """A trajectory's plain dict with its ``kind`` (and its parts', for a mission)."""
    kind = next(k for k, cls in TRAJECTORIES.items() if type(traj) is cls)
    if isinstance(traj, Mission):
        plain = {"parts": [_tagged_trajectory(p, _plain(p)) for p in traj.parts]}
    return {"kind": kind, **plain}


def _plain(obj):
    """Dataclasses to dicts (public fields only), tuples to lists."""
    if dataclasses.is_dataclass(obj):
        return {f.name: _plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)
                if f.init and not f.name.startswith("_")}
    if isinstance(obj, tuple):
        return [_plain(v) for v in obj]
    return obj


# --- building dataclasses from dicts, with errors that name the key ---------

# The validator itself is `bsrtrack.config`; scenarios add their tagged tables.
_coerce, _schema = coerce, schema


def _special(cls, name, value, key):
    """The scenario's fields that need more than their type (`bsrtrack.config.build`)."""
    if cls is Scenario and name == "trajectory":
        return _build_trajectory(value, key)
    if cls is Scenario and name == "controller":
        return _build_controller(value, key)
    if cls is Mission and name == "parts":
        return tuple(value)  # built by _build_trajectory
    if cls is Scenario and name == "model":
        return _build(BSRParams, value, key)
    if cls is Disturbance and name == "events":
        if not isinstance(value, list):
            raise ConfigError(f"{key} must be an array of tables ([[{key}]])")
        return tuple(_build(ForceEvent, v, f"{key}[{i}]") for i, v in enumerate(value))
    return NotImplemented


def _build(cls, data, path):
    return build(cls, data, path, _special)


def _build_tagged(data, path, tag, registry, default):
    """A table whose ``tag`` key (``kind``, ``type``) picks its dataclass from ``registry``."""
    if not isinstance(data, dict):
        raise ConfigError(f"{path} must be a table, got {show(data)}")
    data = dict(data)
    name = data.pop(tag, default)
    if not isinstance(name, str) or name not in registry:
        raise ConfigError(f"{path}.{tag} must be one of {', '.join(map(repr, registry))}, "
                          f"got {show(name)}")
    return name, data


#: Fields of the mission kinds that take one number or a list of them.
_NUMBER_OR_LIST = ("radius", "dwell")


def _build_trajectory(data, path, registry=TRAJECTORIES):
    kind, data = _build_tagged(data, path, "kind", registry, "straight")
    base = data.pop("_base_dir", None)
    if TRAJECTORIES[kind] is CsvTrajectory and base and "path" in data:
        data["path"] = str(Path(base) / data["path"])
    hints = _schema(TRAJECTORIES[kind])[0]
    for key in _NUMBER_OR_LIST:
        if hints.get(key) is tuple and key in data and not isinstance(
                data[key], (list, tuple, bool, str, dict)):
            data[key] = [data[key]]
    if TRAJECTORIES[kind] is Mission:
        parts = data.get("parts", [])
        if not isinstance(parts, (list, tuple)):
            raise ConfigError(f"{path}.parts must be an array of tables ([[{path}.parts]])")
        data["parts"] = tuple(p if not isinstance(p, dict) else _build_trajectory(
            {**p, "_base_dir": base} if base else p, f"{path}.parts[{i}]", MISSION_PARTS)
            for i, p in enumerate(parts))
    return _build(TRAJECTORIES[kind], data, path)


def _build_controller(data, path):
    ctype, data = _build_tagged(data, path, "type", CONTROLLERS, "adrc")
    return _build(CONTROLLERS[ctype](), data, path)


def scenario_from_dict(data):
    """Build a `Scenario` from a nested dict (as read from TOML)."""
    return _build(Scenario, data, "")


# --- files, names and overrides ----------------------------------------------

def _builtin_dir():
    return resources.files("bsrtrack") / "scenarios"


def list_scenarios():
    """Names of the scenarios shipped with the package, sorted."""
    return sorted(p.name[:-5] for p in _builtin_dir().iterdir() if p.name.endswith(".toml"))


_read_toml, _parse_value = read_toml, parse_value


def _set_key(data, key, value, copy_path=False):
    """Set dotted ``key`` in nested dict ``data`` (sections created as needed).

    With ``copy_path`` the sections along the key are copied first, so
    sections shared with other dicts are left as they were.
    """
    parts = key.strip().split(".")
    if not all(parts):
        raise ConfigError(f"override key {key!r} is not a dotted name")
    node = data
    for part in parts[:-1]:
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ConfigError(f"override {key!r}: {part!r} is not a section")
        if copy_path:
            child = node[part] = dict(child)
        node = child
    node[parts[-1]] = value


def apply_overrides(data, overrides):
    """Apply ``KEY=VALUE`` strings (dotted keys) to a nested dict; returns a copy."""
    data = copy.deepcopy(data)
    for item in overrides or ():
        if "=" not in item:
            raise ConfigError(f"override {item!r} must look like KEY=VALUE, "
                              "e.g. controller.yaw.kp=0.09")
        key, text = item.split("=", 1)
        _set_key(data, key, _parse_value(text.strip()))
    return data


class ScenarioEditor:
    """Copies of a scenario with some dotted keys set, validated like a file.

    ``editor.with_values({"plant.m11": 5.0})`` builds the scenario through
    the same `scenario_from_dict` path as a TOML file, so it coerces and
    checks the values with the same rules and messages; sections no key
    touches are reused as they are.  Used by `bsrtrack.simulate_batch`.
    """

    def __init__(self, scenario, keys):
        self.scenario = scenario
        # The scenario as a dict of its sections: the sections (and
        # sub-sections) on a key's path as plain dicts, to be rebuilt, the
        # others as the validated objects they are.
        self._data = _shallow(scenario)
        if self._data.get("model") is None:
            self._data.pop("model", None)
        for key in keys:
            node, parts = self._data, key.split(".")
            for part in parts[:-1]:
                child = node.get(part)
                if part == "model" and node is self._data and child is None:
                    child = {}
                if dataclasses.is_dataclass(child):
                    child = _shallow(child)
                if not isinstance(child, dict):
                    break  # unknown or not a section: scenario_from_dict names it
                node[part] = child
                node = child

    def with_values(self, values):
        """The scenario with ``values`` (dotted key -> value) set."""
        data = dict(self._data)  # _set_key copies the sections it changes
        for key, value in values.items():
            _set_key(data, key, value, copy_path=True)
        return scenario_from_dict(data)


def _shallow(obj):
    """A dataclass as a dict of its public fields (the tag of tagged sections added)."""
    out = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)
           if f.init and not f.name.startswith("_")}
    for name, cls in TRAJECTORIES.items():
        if type(obj) is cls:
            out["kind"] = name
    for name, cls in CONTROLLERS.items():
        if name != "nmpc" and type(obj) is cls():  # nmpc: not imported unless used
            out["type"] = name
    if type(obj).__name__ == "NMPCConfig":
        out["type"] = "nmpc"
    if isinstance(obj, Disturbance):
        out["events"] = list(obj.events)
    return out


def load_scenario(name_or_path, overrides=None):
    """Load a shipped scenario by name, or a TOML file by path.

    Parameters
    ----------
    name_or_path : str or Path
        A name from `list_scenarios` (e.g. ``"paper-circle"``), a path to
        a ``.toml`` file, or a results folder (its ``scenario.toml``).
    overrides : list of str, optional
        ``KEY=VALUE`` strings, e.g. ``["controller.yaw.kp=0.09"]``.

    Returns
    -------
    Scenario
    """
    name = str(name_or_path)
    path = Path(name)
    try:
        os.stat(path)
    except FileNotFoundError:
        if os.path.islink(path):
            raise ConfigError(f"scenario file {show(name)} is a symbolic link to nothing "
                              "(or a loop of links)") from None
    except OSError as exc:  # a loop of links, a name longer than the file system allows
        raise ConfigError(f"scenario file {show(name)}: {exc.strerror}") from None
    if path.is_dir() and (path / "scenario.toml").is_file():  # a results folder
        path = path / "scenario.toml"
        name = str(path)
    if path.suffix == ".json":
        raise ConfigError(f"scenario files are TOML, got {name!r}; a results folder's "
                          "scenario.toml re-runs it")
    if path.suffix == ".toml" or path.exists():
        if path.is_dir():
            raise ConfigError(f"{show(name)} is a folder, not a scenario file (a results "
                              "folder holds scenario.toml)")
        data = read_toml_file(path, "scenario file")  # BOM, FIFO, bad bytes: one line each
        default_name = path.stem
    else:
        builtin = _builtin_dir() / f"{name}.toml"
        if not builtin.is_file():
            raise ConfigError(f"unknown scenario {show(name)}; known: {', '.join(list_scenarios())} "
                              "(or give a path to a .toml file)")
        data = _read_toml(builtin.read_text(encoding="utf-8"), name)
        default_name = name
    data.setdefault("name", default_name)
    data = apply_overrides(data, overrides)
    if isinstance(data.get("trajectory"), dict) and path.is_file():
        data["trajectory"]["_base_dir"] = str(path.resolve().parent)
    return scenario_from_dict(data)
