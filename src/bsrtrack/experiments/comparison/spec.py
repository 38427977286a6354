"""A comparison spec: controllers, paths and their sets, conditions and draws.

One TOML file names everything a comparison runs; `load_spec` reads it with
the scenario's validator (`bsrtrack.config.build`), so a wrong key or type is
refused in the scenario's one line::

    [comparison]            # ComparisonTable: draws, seed, run length, ...
    draws = 1000
    [controllers.adrc-plus] # a scenario's [controller] table, or preset = "NAME"
    preset = "tuned-adrc-plus"
    [paths.circle]          # a [trajectory] table, or a path of the catalogue by name
    set = "design"
    [conditions.mismatch]   # scenario overrides, and what each draw draws
    draw = ["plant", "pose"]

The shipped specs are ``protocol`` (the evaluation protocol, the default of
``bsrtrack compare``) and ``grid`` (a small grid of fixed conditions); see
``bsrtrack/experiments/specs/``.
"""

import dataclasses
from importlib import resources
from pathlib import Path

from ..._validate import fail, integer, positive, show
from ...config import build, check_seed, parse_assignments, read_toml, read_toml_file
from ...errors import ConfigError
from . import definitions as D

__all__ = ["SETS", "DRAWN", "ComparisonSpec", "ComparisonTable", "ControllerEntry",
           "PathEntry", "Condition", "load_spec", "list_specs"]

#: The path sets, in the order the report shows them.
SETS = ("held-out", "missions", "design")
#: What a condition may draw per draw: plant factors, the start pose, the current's direction.
DRAWN = ("plant", "pose", "current")
#: Scenario sections a condition may not set: the comparison owns them.
_OWNED = ("trajectory", "initial", "controller", "model", "name")


@dataclasses.dataclass(frozen=True)
class ComparisonTable:
    """The ``[comparison]`` table of a spec.

    Attributes
    ----------
    title : str
        The report's title.
    base : str
        The scenario every cell starts from (plant, thrusters, disturbance,
        camera, rates); its plant is the controllers' model in every cell.
    draws : int
        Draws per cell (a controller's ``draws`` may lower it).  Draw ``i``
        runs on disturbance seed ``i``.
    seed : int
        Seed of the draws (plant factors, start poses, current directions):
        the same for every controller.
    duration : float
        Run length [s] (a path's ``duration`` overrides it).
    window : float
        Final window the final-window e_d averages over [s].
    lost : float or None
        Lost-path threshold [m]: e_d above it at any control instant of the
        final window is lost (``simulation.lost_distance``); None: the base
        scenario's.
    mismatch : tuple
        ``(lo, hi)``: a condition that draws ``plant`` multiplies each of
        m11, m22, m33, d11, d22, d33 by its own U[lo, hi] factor.
    current_speed : float
        Speed of the current a condition that draws ``current`` sets, in a
        drawn direction [m/s].
    decimate : int
        0: metrics only; n > 0: keep every n-th period of each run's trace
        and draw the trace plots (``plots/``).
    """

    title: str = "Controller comparison"
    base: str = "adrc-plus-straight"
    draws: int = 1000
    seed: int = D.DRAW_SEED
    duration: float = 150.0
    window: float = 30.0
    lost: float | None = None
    mismatch: tuple = (0.5, 1.5)
    current_speed: float = 0.03
    decimate: int = 0

    def __post_init__(self):
        integer(self, "draws", 1, 10**9)
        integer(self, "decimate", 0, 10**9)
        check_seed(self.seed, f"{type(self).__name__}.seed")
        positive(self, "duration", "window", "current_speed")
        if self.lost is not None:
            positive(self, "lost")
        lo_hi = self.mismatch
        if len(lo_hi) != 2 or not 0 < lo_hi[0] <= lo_hi[1]:
            fail(self, "mismatch", "must be [lo, hi] with 0 < lo <= hi", lo_hi)


@dataclasses.dataclass(frozen=True)
class ControllerEntry:
    """A ``[controllers.NAME]`` table: a scenario's ``[controller]`` table (with
    ``type``) or ``preset``, and these keys.

    Attributes
    ----------
    preset : str
        A scenario (name or file) whose controller is compared, instead of a
        ``type`` table; ``bsrtrack compare --presets DIR`` takes
        ``DIR/PRESET.toml`` instead where it exists.
    draws : int or None
        Draws per cell for this controller, at most ``comparison.draws``
        (None: all of them).
    cells : dict
        For a controller that runs in Python (not compiled): ``"PATH/CONDITION"
        -> share`` of its draws (0 < share <= 1), the only cells it runs; {}:
        every cell.
    config : object
        The controller configuration (built from the table or the preset; not
        a key of the table).
    """

    preset: str = ""
    draws: int | None = None
    cells: dict = dataclasses.field(default_factory=dict)
    config: object = dataclasses.field(default=None, init=False, compare=False)

    def __post_init__(self):
        if self.draws is not None:
            integer(self, "draws", 0, 10**9)
        for key, share in self.cells.items():
            if isinstance(share, bool) or not isinstance(share, (int, float)) \
                    or not 0 < share <= 1:
                raise ConfigError(f"ControllerEntry.cells.{key} must be a share in (0, 1], got "
                                  f"{show(share)}")


@dataclasses.dataclass(frozen=True)
class PathEntry:
    """A ``[paths.NAME]`` table: a ``[trajectory]`` table (with ``kind``), or no
    trajectory keys for the catalogue's path of that name, and these keys.

    Attributes
    ----------
    set : str or None
        ``"design"`` (what anything was designed or tuned on), ``"held-out"``
        or ``"missions"`` (labelled feasible or not, never refused); None: the
        catalogue's set (required for a path given by its table).
    duration : float or None
        Run length of this path's cells [s]; None: ``comparison.duration``.
    initial : tuple or None
        Start pose ``(x, y, psi)`` [m, m, rad] where a condition draws none;
        None: the base scenario's.
    trajectory : object
        The trajectory (built from the table or taken from the catalogue; not a
        key of the table).
    """

    set: str | None = None
    duration: float | None = None
    initial: tuple | None = None
    trajectory: object = dataclasses.field(default=None, init=False, compare=False)

    def __post_init__(self):
        if self.set is not None and self.set not in SETS:
            fail(self, "set", f"must be one of {', '.join(map(repr, SETS))}", self.set)
        if self.duration is not None:
            positive(self, "duration")
        if self.initial is not None and len(self.initial) != 3:
            fail(self, "initial", "must be 3 numbers (x, y, psi)", self.initial)


@dataclasses.dataclass(frozen=True)
class Condition:
    """A ``[conditions.NAME]`` table.

    Attributes
    ----------
    set : tuple of str
        Scenario overrides ``"KEY=VALUE"`` (``camera.latency=2``); trajectory,
        initial, controller and model belong to the comparison.
    draw : tuple of str
        What each draw draws: ``"plant"`` (mismatch factors), ``"pose"`` (start
        pose up to 1 m off the path's start, any heading), ``"current"`` (the
        current's direction).
    paths : tuple of str
        The only paths this condition runs on; empty: every path.
    """

    set: tuple[str, ...] = ()
    draw: tuple[str, ...] = ()
    paths: tuple[str, ...] = ()

    def __post_init__(self):
        for what in self.draw:
            if what not in DRAWN:
                fail(self, "draw", f"must name some of {', '.join(map(repr, DRAWN))}", what)
        for key in parse_assignments(self.set, f"{type(self).__name__}.set"):
            if key.split(".")[0] in _OWNED:
                raise ConfigError(f"Condition.set {key}: {key.split('.')[0]} belongs to the "
                                  "comparison (paths and controllers), not to a condition")


@dataclasses.dataclass(frozen=True)
class _File:
    """The top-level tables of a spec file."""

    comparison: ComparisonTable = dataclasses.field(default_factory=ComparisonTable)
    controllers: dict = dataclasses.field(default_factory=dict)
    paths: dict = dataclasses.field(default_factory=dict)
    conditions: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class ComparisonSpec(ComparisonTable):
    """A comparison, frozen: the ``[comparison]`` values and the named entries.

    Attributes
    ----------
    controllers : dict
        Name -> `ControllerEntry` (its ``config``: the controller configuration).
    paths : dict
        Name -> `PathEntry` (its ``trajectory``: the trajectory object).
    conditions : dict
        Name -> `Condition`.
    name : str
        The spec's name (a shipped spec's, or the file's stem).
    source : str
        The file's text, copied into the results folder.
    """

    controllers: dict = dataclasses.field(default_factory=dict)
    paths: dict = dataclasses.field(default_factory=dict)
    conditions: dict = dataclasses.field(default_factory=dict)
    name: str = "custom"
    source: str = ""

    def __post_init__(self):
        super().__post_init__()
        for key in ("controllers", "paths", "conditions"):
            if not getattr(self, key):
                raise ConfigError(f"{self.name}: needs at least one [{key}.NAME] table")
        for cname, cond in self.conditions.items():
            for p in cond.paths:
                if p not in self.paths:
                    raise ConfigError(f"conditions.{cname}.paths: unknown path {p!r}; paths "
                                      f"of the spec: {', '.join(self.paths)}")

    # --- what the runner asks ------------------------------------------------

    def set_of(self, path):
        """The set of ``path`` (``design``, ``held-out`` or ``missions``)."""
        return self.paths[path].set

    def duration_of(self, path):
        """Run length of ``path``'s cells [s] (a path not in the spec: ``duration``)."""
        entry = self.paths.get(path)
        return self.duration if entry is None or entry.duration is None else entry.duration

    def draws_of(self, controller):
        """Draws per cell of ``controller``."""
        n = self.controllers[controller].draws
        return self.draws if n is None else min(n, self.draws)

    def cells(self, paths=None):
        """``(path, condition)`` of every cell, path by path in the spec's order."""
        for p in self.paths if paths is None else paths:
            for c, cond in self.conditions.items():
                if not cond.paths or p in cond.paths:
                    yield p, c

    def by_set(self):
        """``{set: [path, ...]}`` in the order of `SETS`, sets without paths left out."""
        out = {s: [p for p, e in self.paths.items() if e.set == s] for s in SETS}
        return {s: v for s, v in out.items() if v}

    # --- narrower or changed copies --------------------------------------------

    def select(self, controllers=None, paths=None, sets=None):
        """A copy with only these controllers, paths and sets (None: all); conditions
        left without a path are dropped.  An unknown name is one `ConfigError`."""
        def pick(table, names, what):
            if names is None:
                return dict(table)
            for n in names:
                if n not in table:
                    raise ConfigError(f"unknown {what} {n!r}; {what}s of the spec "
                                      f"{self.name!r}: {', '.join(table)}")
            return {k: v for k, v in table.items() if k in names}
        ctrls = pick(self.controllers, controllers, "controller")
        chosen = pick(self.paths, paths, "path")
        if sets is not None:
            for s in sets:
                if s not in SETS:
                    raise ConfigError(f"unknown set {s!r}; sets: {', '.join(SETS)}")
            chosen = {k: v for k, v in chosen.items() if v.set in sets}
        if not chosen:
            raise ConfigError(f"no path of the spec {self.name!r} is in the sets "
                              f"{', '.join(sets or ())}")
        conds = {}
        for k, c in self.conditions.items():
            if not c.paths:
                conds[k] = c
            elif any(p in chosen for p in c.paths):
                conds[k] = dataclasses.replace(c, paths=tuple(p for p in c.paths if p in chosen))
        return dataclasses.replace(self, controllers=ctrls, paths=chosen, conditions=conds)

    def with_draws(self, draws=None, seed=None, controller_draws=None):
        """A copy with other draw counts (``controller_draws``: name -> draws; 0 drops
        the controller) or another seed of the draws."""
        spec = self
        if draws is not None:
            spec = _replace(spec, "--draws", draws=draws)
        if seed is not None:
            spec = _replace(spec, "--seed", seed=seed)
        ctrls = dict(spec.controllers)
        for name, n in (controller_draws or {}).items():
            if name not in ctrls:
                continue
            if n == 0:
                del ctrls[name]
            else:
                ctrls[name] = _entry(dataclasses.replace(ctrls[name], draws=n),
                                     ctrls[name].config)
        return dataclasses.replace(spec, controllers=ctrls)

    def with_presets(self, folder):
        """A copy whose ``preset`` controllers come from ``folder/PRESET.toml`` where
        it exists (a ``bsrtrack compare --tune`` output)."""
        from ...scenario import load_scenario
        ctrls = {}
        for name, e in self.controllers.items():
            local = Path(folder) / f"{e.preset}.toml"
            ctrls[name] = _entry(e, load_scenario(str(local)).controller) \
                if e.preset and local.is_file() else e
        return dataclasses.replace(self, controllers=ctrls)


def _replace(spec, option, **values):
    """``dataclasses.replace`` with the option's name in the message."""
    try:
        return dataclasses.replace(spec, **values)
    except ConfigError as exc:
        name = next(iter(values))
        raise ConfigError(str(exc).replace(f"ComparisonSpec.{name}", option)) from None


def _entry(entry, config):
    """A copy of ``entry`` carrying ``config`` (built from the table, not a table key)."""
    entry = dataclasses.replace(entry)
    object.__setattr__(entry, "config", config)
    return entry


# --- reading -------------------------------------------------------------------

def _specs_dir():
    return resources.files("bsrtrack") / "experiments" / "specs"


def list_specs():
    """Names of the shipped specs."""
    return sorted(p.name[:-5] for p in _specs_dir().iterdir() if p.name.endswith(".toml"))


def _split(table, keys):
    table = dict(table)
    return {k: table.pop(k) for k in keys if k in table}, table


def _controller(name, table, key):
    from ...scenario import _build_controller, load_scenario
    if not isinstance(table, dict):
        raise ConfigError(f"{key} must be a table, got {show(table)}")
    opts, rest = _split(table, ("preset", "draws", "cells"))
    entry = build(ControllerEntry, opts, key)
    if entry.preset:
        if rest:
            raise ConfigError(f"{key}: preset and controller keys ({', '.join(rest)}) cannot be "
                              "mixed; give one or the other")
        try:
            return _entry(entry, load_scenario(entry.preset).controller)
        except ConfigError as exc:
            raise ConfigError(f"{key}.preset: {exc}") from None
    return _entry(entry, _build_controller(rest, key))


def _path(name, table, key):
    from ...scenario import _build_trajectory
    if not isinstance(table, dict):
        raise ConfigError(f"{key} must be a table, got {show(table)}")
    opts, rest = _split(table, ("set", "duration", "initial"))
    entry = build(PathEntry, opts, key)
    if rest:
        traj = _build_trajectory(rest, key)
        if entry.set is None:
            raise ConfigError(f"{key}.set is required (one of {', '.join(SETS)})")
    elif name in D.CATALOGUE:
        traj = D.CATALOGUE[name]
        if entry.set is None:
            entry = dataclasses.replace(entry, set=D.SET_OF[name])
    else:
        raise ConfigError(f"{key}: no trajectory keys (kind = ...) and no catalogue path "
                          f"{name!r}; catalogue paths: {', '.join(D.CATALOGUE)}")
    entry = dataclasses.replace(entry)
    object.__setattr__(entry, "trajectory", traj)
    return entry


def _from_compare_file(data):
    """A ``[compare]`` file of earlier versions as a spec's tables: seeds are draws,
    trajectories are design paths, and nothing is drawn."""
    old = dict(data.get("compare", {}))
    if not isinstance(old, dict):
        raise ConfigError(f"compare must be a table, got {show(old)}")
    table = {"title": "Controller comparison"}
    for new, was in (("base", "base"), ("draws", "seeds"), ("duration", "duration"),
                     ("window", "steady_window"), ("decimate", "decimate")):
        if was in old:
            table[new] = old.pop(was)
    for key in old:  # a key the old [compare] table did not have either
        raise ConfigError(f"unknown key compare.{key}; valid keys of compare: base, decimate, "
                          "duration, seeds, steady_window")
    table.setdefault("base", "paper-straight-los")
    table.setdefault("draws", 20)
    table.setdefault("duration", 80.0)
    table.setdefault("window", 20.0)
    table.setdefault("decimate", 10)
    paths = {}
    for name, t in data.get("trajectories", {}).items():
        paths[name] = {"set": "design", **t} if isinstance(t, dict) else t
    rest = {k: v for k, v in data.items() if k not in ("compare", "trajectories")}
    return {**rest, "comparison": table, "paths": paths}


def load_spec(name_or_path=None):
    """Read and validate a comparison spec.

    Parameters
    ----------
    name_or_path : str or path, optional
        A shipped spec's name (`list_specs`: ``protocol``, ``grid``) or a TOML
        file; None: ``protocol``.  A file with a ``[compare]`` table (the
        format of earlier versions) is read as a spec: its ``seeds`` are
        draws, its ``trajectories`` design paths.

    Returns
    -------
    ComparisonSpec

    Raises
    ------
    ConfigError
        One line naming the key and what would be valid.
    """
    name = "protocol" if name_or_path is None else str(name_or_path)
    if name in list_specs() and not Path(name).exists():
        text = (_specs_dir() / f"{name}.toml").read_text(encoding="utf-8")
        data = read_toml(text, f"{name}.toml")
    else:
        data = read_toml_file(name, "comparison spec")
        text = Path(name).read_bytes().decode("utf-8-sig")
        name = Path(name).stem or "custom"
    if "compare" in data:
        try:
            return _load(_from_compare_file(data), name, text)
        except ConfigError as exc:  # named as the file spells them
            msg = str(exc)
            for was, now in (("comparison.draws", "compare.seeds"),
                             ("comparison.window", "compare.steady_window"),
                             ("comparison.", "compare."), ("paths.", "trajectories.")):
                msg = msg.replace(was, now)
            raise ConfigError(msg) from None
    return _load(data, name, text)


def _load(data, name, text):
    """A `ComparisonSpec` from a spec file's tables."""
    top = build(_File, data, "")
    for key in ("controllers", "paths", "conditions"):
        for entry, table in getattr(top, key).items():
            if not isinstance(table, dict):
                raise ConfigError(f"{key}.{entry} must be a table, got {show(table)}")
    controllers = {n: _controller(n, t, f"controllers.{n}") for n, t in top.controllers.items()}
    paths = {n: _path(n, t, f"paths.{n}") for n, t in top.paths.items()}
    conditions = {n: build(Condition, t, f"conditions.{n}") for n, t in top.conditions.items()}
    c = top.comparison
    _check_scenarios(c.base, conditions)
    values = {f.name: getattr(c, f.name) for f in dataclasses.fields(ComparisonTable)}
    return ComparisonSpec(**values, controllers=controllers, paths=paths, conditions=conditions,
                          name=name, source=text)


def _check_scenarios(base, conditions):
    """The base scenario and each condition's overrides on it build, or one line naming
    the key (now, not after the cells before it have run)."""
    from ...scenario import load_scenario
    try:
        load_scenario(base)
    except ConfigError as exc:
        raise ConfigError(f"comparison.base: {exc}") from None
    for name, cond in conditions.items():
        try:
            load_scenario(base, list(cond.set))
        except ConfigError as exc:
            raise ConfigError(f"conditions.{name}.set: {exc}") from None
