"""Equal-budget tuning of the compiled controllers on the design paths (Optuna).

Every controller gets the same procedure and budget: ``trials`` evaluations
of Optuna's TPE sampler (seeded; the first trial is the shipped values),
each over the same ``draws`` random-mismatch draws with drawn initial poses
on each path of ``TUNE_PATHS`` (design paths only).  The draws come from
their own seed (``TUNE_SEED``), not the protocol's, so nothing is reported
from a draw set that was tuned on.  The objective is the mean over runs of
``min(e_d, LOST)`` plus ``LOST`` for each lost run: a loss costs more than
any tracking error.  Search ranges: each gain within 1/4..4 times its
shipped value (log-uniform); X and Y share their gains.

The result ships as scenario presets ``tuned-<controller>`` (the as-printed
robot of ``adrc-plus-circle`` with the tuned ``[controller]``), which the
protocol compares.  This is a small stand-in for a general ``tune`` command.
"""

import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np

from ..batch import simulate_batch
from ..io import atomic_write_text
from . import protocol as P

TUNE_SEED = 777
TUNE_PATHS = ("straight", "circle", "circle-0.5")

#: name -> (key, kind): ``xy.`` keys set the X and Y channel together;
#: kind "log" (1/4..4 x the shipped value) or (lo, hi) for a uniform range.
SPACES = {
    "adrc": ("xy.kp", "xy.kd", "xy.wo", "yaw.kp", "yaw.kd", "yaw.wo", "los_gain"),
    "adrc-plus": ("xy.kp", "xy.kd", "xy.wo", "yaw.kp", "yaw.kd", "yaw.wo", "los_gain",
                  "surge_gate", "speed_margin"),
    "pid": ("xy.kp", "xy.ki", "xy.kd", "yaw.kp", "yaw.ki", "yaw.kd", "los_gain"),
    "smc": ("xy.lam", "xy.gain", "xy.phi", "yaw.lam", "yaw.gain", "yaw.phi", "los_gain"),
}


def _get(cfg, key):
    obj = cfg
    for part in key.replace("xy.", "x.").split("."):
        obj = getattr(obj, part)
    return float(obj)


def apply(cfg, values):
    """``cfg`` with ``values`` (search key -> value) set; ``xy.`` sets X and Y."""
    for key, v in values.items():
        targets = [key.replace("xy.", "x."), key.replace("xy.", "y.")] if key.startswith("xy.") \
            else [key]
        for k in targets:
            cfg = _set(cfg, k.split("."), float(v))
    return cfg


def _set(obj, parts, value):
    """``dataclasses.replace`` along a dotted path (the dataclasses validate)."""
    if len(parts) == 1:
        return dataclasses.replace(obj, **{parts[0]: value})
    return dataclasses.replace(obj, **{parts[0]: _set(getattr(obj, parts[0]), parts[1:], value)})


def score(cfg, draws_n, d):
    """The objective (lower is better) and the fraction of runs lost."""
    costs, lost = [], []
    idx = np.arange(draws_n)
    for p in TUNE_PATHS:
        sc = P.base_scenario(p, P.DESIGN[p], "mismatch", cfg)
        b = simulate_batch(sc, idx, P.cell_overrides(sc, p, "mismatch", d, idx))
        ed = np.asarray(b.metrics["ed_ss"], dtype=float)
        bad = ~P.completed(b.status) | ~(ed <= P.LOST)
        costs.append(np.where(bad, 2 * P.LOST, np.minimum(ed, P.LOST)))
        lost.append(bad)
    return float(np.mean(costs)), float(np.mean(lost))


def tune(name, cfg, trials=40, draws_n=40, seed=0):
    """Tune one controller; returns (best values, best score, history)."""
    import optuna
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    d = P.draws(draws_n, seed=TUNE_SEED)
    keys = SPACES[name]
    base = {k: _get(cfg, k) for k in keys}
    sampler = optuna.samplers.TPESampler(seed=seed)
    study = optuna.create_study(direction="minimize", sampler=sampler)
    study.enqueue_trial(base)
    history = []

    def objective(trial):
        vals = {}
        for k in keys:
            v0 = base[k]
            if v0 > 0:
                vals[k] = trial.suggest_float(k, v0 / 4, v0 * 4, log=True)
            else:  # an option that is off: search a small range including off
                vals[k] = trial.suggest_float(k, 0.0, 4.0 if k == "surge_gate" else 0.3)
        try:
            s, lost = score(apply(cfg, vals), draws_n, d)
        except Exception as exc:  # an invalid combination: the worst score
            from ..errors import ConfigError
            if not isinstance(exc, ConfigError):
                raise
            s, lost = 2 * P.LOST, 1.0
        history.append({"values": vals, "score": s, "lost": lost})
        return s

    study.optimize(objective, n_trials=trials)
    return study.best_params, study.best_value, history


def preset_text(name, cfg, values, best, trials, draws_n):
    """A scenario TOML: the as-printed robot with the tuned controller."""
    from ..scenario import _plain
    base = (Path(__file__).resolve().parent.parent / "scenarios" / "adrc-plus-circle.toml")
    text = base.read_text(encoding="utf-8")
    head, _, _ = text.partition("[controller]")
    head = head.replace('name = "adrc-plus-circle"', f'name = "tuned-{name}"')
    head = head.replace(head.splitlines()[1], f'description = "{name}, tuned by the equal-budget '
                        f'search on the design paths ({trials} trials x {draws_n} draws x '
                        f'{len(TUNE_PATHS)} paths; score {best:.4f})."')
    head = head.replace(head.splitlines()[2], 'reading = "as-printed plant and thrusters; '
                        'controller gains from bsrtrack.experiments.tuning"')
    lines = [head.rstrip() + "\n", "[controller]"]
    plain = _plain(cfg)
    from ..scenario import CONTROLLERS
    ctype = next(k for k, c in CONTROLLERS.items() if k != "nmpc" and type(cfg) is c())
    lines.append(f'type = "{ctype}"')
    tables = []
    for key, v in plain.items():
        if isinstance(v, dict):
            tables.append((key, v))
        else:
            lines.append(f"{key} = {_toml(v)}")
    for key, tab in tables:
        lines.append(f"[controller.{key}]")
        lines += [f"{k} = {_toml(v)}" for k, v in tab.items()]
    return "\n".join(lines) + "\n"


def _toml(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return repr(float(v)) if isinstance(v, float) else repr(v)


def tune_all(trials=40, draws_n=40, out_dir=None, progress=print):
    """Tune every compiled controller with the same budget; write the presets."""
    out_dir = Path(out_dir) if out_dir else Path(__file__).resolve().parent.parent / "scenarios"
    report = {}
    for name, cfg in P.controllers(tuned=False).items():
        t0 = time.perf_counter()
        values, best, history = tune(name, cfg, trials, draws_n)
        tuned = apply(cfg, values)
        atomic_write_text(out_dir / f"tuned-{name}.toml",
                          preset_text(name, tuned, values, best, trials, draws_n))
        report[name] = {"best": best, "values": values, "shipped_score": history[0]["score"],
                        "best_lost": min(h["lost"] for h in history if math.isclose(
                            h["score"], best)), "seconds": time.perf_counter() - t0}
        if progress:
            progress(f"  {name}: score {history[0]['score']:.4f} -> {best:.4f} "
                     f"({report[name]['seconds']:.0f} s)")
    return report


def tuned_config(name):
    """The controller config of the shipped ``tuned-<name>`` preset, or None."""
    from ..errors import ConfigError
    from ..scenario import load_scenario
    try:
        return load_scenario(f"tuned-{name}").controller
    except ConfigError:
        return None


__all__ = ["tune", "tune_all", "tuned_config", "score", "apply", "SPACES"]
