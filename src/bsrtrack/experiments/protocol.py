"""The evaluation protocol under its earlier names, for studies and scripts that use them.

The protocol is the ``protocol`` spec of `bsrtrack.experiments.comparison`
(``bsrtrack compare protocol``; ``experiments/specs/protocol.toml``).  The
names here read it: the constants are its values, and `base_scenario` and
`cell_overrides` build a cell's scenario and per-draw values through the one
runner (`bsrtrack.experiments.comparison.runner`).  Nothing here is a
setting: to change what runs, write a spec.
"""

import dataclasses
import functools

import numpy as np

from .comparison import definitions as _D
from .comparison import runner as _R
from .comparison.definitions import (  # noqa: F401  (names of this module)
    DESIGN,
    DRAW_SEED,
    HELD_OUT,
    MISSIONS,
    PLANT_FIELDS,
    WHOLE_RUN,
    _random_waypoints,
    controllers,
    draws,
)
from .comparison.runner import (  # noqa: F401  (names of this module)
    batch_distribution,
    completed,
    current_split,
    distribution,
)
from .comparison.spec import PathEntry, load_spec


@functools.cache
def spec():
    """The protocol spec (`bsrtrack.experiments.comparison.spec.load_spec`)."""
    return load_spec("protocol")


_S = spec()
DURATION, WINDOW, LOST = _S.duration, _S.window, _S.lost  # [s], [s], [m]
CURRENT_SPEED = _S.current_speed  # [m/s]
MISSION_DURATION = max(_S.duration_of(p) for p in MISSIONS)  # [s]
CONDITIONS = tuple(_S.conditions)
PAPER_POSE_PATHS = _S.conditions["mismatch-paper-pose"].paths


def _with_paths(paths):
    """The protocol spec on these paths (name -> trajectory): a catalogue name keeps
    its entry, another name is a held-out path."""
    s = spec()
    entries = {}
    for name, traj in paths.items():
        entry = s.paths.get(name) or PathEntry(set=_D.SET_OF.get(name, "held-out"))
        entry = dataclasses.replace(entry)
        object.__setattr__(entry, "trajectory", traj)
        entries[name] = entry
    return dataclasses.replace(s, paths=entries, conditions={
        k: dataclasses.replace(c, paths=tuple(p for p in c.paths if p in entries))
        for k, c in s.conditions.items() if not c.paths or set(c.paths) & set(entries)})


def duration_of(path):
    """Run length of a path's cells in the protocol [s]."""
    return spec().duration_of(path)


def base_scenario(path, traj, condition, controller):
    """The protocol's scenario of one cell (before per-draw overrides)."""
    return _R.cell_scenario(_with_paths({path: traj}), controller, path, condition)


def cell_overrides(sc, path, condition, d, idx):
    """The protocol's per-draw overrides of a cell for draws ``idx``."""
    return _R.draw_overrides(spec(), sc, condition, d, idx)


def cells(paths):
    """``(path, condition)`` of the protocol's cells on ``paths``."""
    return _with_paths(dict.fromkeys(paths)).cells()


def check_paths(paths):
    """Refuse (ConfigError naming the path and the limit) any infeasible path of ``paths``
    (name -> trajectory) that is not a mission."""
    _R.check_paths(_with_paths(paths))


def current_feasible(paths, d, n):
    """Per path of ``paths``, which of draws ``0 .. n-1`` the protocol's current leaves
    feasible."""
    return _R.current_feasible(_with_paths(paths), d, n)


def _whole(metrics, status):
    """The per-draw arrays a cell keeps besides e_d: lost (`is_lost`) and ``WHOLE_RUN``."""
    from ..status import is_lost
    return {"lost": is_lost(status),
            **{k: np.asarray(metrics[k], dtype=float) for k in WHOLE_RUN}}


def _cell(cfg, p, traj, c, n, d):
    """One protocol cell of controller configuration ``cfg`` on path ``p`` (trajectory
    ``traj``) under condition ``c``: ``(ed, ok, whole, failed_solves, seconds)`` of draws
    ``0 .. n-1`` of ``d`` (`bsrtrack.experiments.comparison.runner.run_cell`)."""
    from .comparison.spec import ControllerEntry, _entry
    s = dataclasses.replace(_with_paths({p: traj}),
                            controllers={"cell": _entry(ControllerEntry(), cfg)})
    cell = _R.run_cell(s, "cell", p, c, n, d)
    ed, ok, whole = _R._triple(cell)
    return ed, ok, whole, cell["failed_solves"], cell["seconds"]
