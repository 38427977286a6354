"""Equal tuning effort for the protocol's controllers: one `tune` study each, one budget.

Every compared controller (ADRC, ADRC+, PID, SMC and the NMPC) is tuned by
the same procedure, `bsrtrack.experiments.tune` (Optuna's TPE, then a
coordinate polish from the best trial; the study in SQLite, trials run as
Dask tasks), with the same `Budget`: the same number of trials, each over
the same random runs on every design path
(`protocol.DESIGN`: nothing held out is ever tuned on):

- plant mismatch: every parameter of eq. (3-4) scaled by its own factor
  from U[0.5, 1.5], the protocol's mismatch;
- the start pose offset by U[-0.7, 0.7] m in x and y and any heading;
- a current of U[-2.1, 2.1] cm/s in x and in y (up to 3 cm/s) and camera noise
  of U[0, 3] mm in x and y and U[0, 5] mrad in heading (the protocol's
  ``current`` and ``camera`` conditions, without the camera's latency);
- the draws come from the study's own seed, not the protocol's draw seed,
  and the runs' simulation seeds (Table I's random forces) from 2,000,000
  (training) and 1,000,000 (validation), not the protocol's 0.., so no
  reported number comes from a run that was tuned on.

The cost is the mean final-window e_d over the runs of all design paths
pooled, a lost run (status not ``tracking``: e_d above 0.15 m, diverged or
failed) counting 0.3 m, more than any tracked run.  (The geometric mean of
the paths' costs, ``Cost.across = "geometric"``, was tried: it tuned ADRC+
to 1.2 mm on the R = 1 m circle and 2-3x worse on the held-out curved
paths; pooled, the curved paths decide, and they are what the held-out set
tests.)  The search ranges follow one rule for everyone: each
parameter within 1/4..4 times its hand-set value (log-uniform), or a stated
range for an option that is off by hand; X and Y share their gains.
ADRC+'s ``speed_margin`` is not searched: it only sets how fast a robot that
starts far behind catches up (on the curved design paths' final windows
under mismatch it changed median and p99 by under 0.5 mm over 300 draws),
which the mean cost cannot see; the
search left it at 0.033 m/s, where catching up from a start facing away
took the straight line's p99 to 27.8 mm.  It keeps its hand-set 0.1 m/s.
Nor is ``hold_radius`` (station keeping at a reference at rest): no design
path stops, so the cost does not depend on it; it keeps its hand-set
0.015 m, chosen on two splines that are in neither set
(``studies/adrc_hold_radius.py``).

The polish (24 trials after TPE's 48, `bsrtrack.experiments.tune.polish_point`)
is there because TPE stalls in ADRC+'s 11 dimensions: with training seeds
0..23 (before `TRAIN_FIRST_SEED`), 96 TPE trials ended on
the same best trial as 48, while doubling that trial's ``current_gain`` alone
lowered the training cost from 0.0067 to 0.0055 m and the validation cost
from 0.0094 to 0.0060 m.  Every controller gets the same 24 polish trials.

`tune_all` writes, per controller, the study folder of `tune` and the
preset ``tuned-<name>.toml`` (the best trial, or the hand-set values where
they do better on the validation runs: `write_preset`) (the as-printed robot on the circle with the
tuned controller) that ``bsrtrack protocol`` compares; the shipped presets in
``bsrtrack/scenarios`` are copies of those (``bsrtrack protocol --tune``).
"""

import dataclasses
import math
import time
from pathlib import Path

from ..errors import ConfigError
from . import protocol as P
from .tune import Cost, Param, TuneConfig

__all__ = ["Budget", "SPACES", "RANDOMIZE", "COST", "search_space", "study_config", "tune_all",
           "preset_scenario", "write_preset"]

#: name -> searched keys (``controller.`` omitted); ``xy.`` keys set X and Y together.
#: (ADRC+'s speed_margin is left out: see the module docstring.)
SPACES = {
    "adrc": ("xy.kp", "xy.kd", "xy.wo", "yaw.kp", "yaw.kd", "yaw.wo", "los_gain"),
    "adrc-plus": ("xy.kp", "xy.kd", "xy.wo", "yaw.kp", "yaw.kd", "yaw.wo", "los_gain",
                  "surge_gate", "yaw_brake", "current_gain", "slip_filter"),
    "pid": ("xy.kp", "xy.ki", "xy.kd", "yaw.kp", "yaw.ki", "yaw.kd", "los_gain"),
    "smc": ("xy.lam", "xy.gain", "xy.phi", "yaw.lam", "yaw.gain", "yaw.phi", "los_gain"),
    "nmpc": ("q_vel", "r_force", "r_rate", "terminal_weight"),
}
#: Ranges of options that are off (0) by hand: (low, high), uniform.
OFF_RANGES = {"surge_gate": (0.0, 8.0), "speed_margin": (0.0, 0.3), "target_rate": (0.0, 3.0)}
#: Where the option itself is bounded, the rule's range is cut to it.
BOUNDS = {"yaw_brake": (0.0, 1.0)}

#: The runs every trial sees (per design path, the same for every controller): every
#: condition of the protocol at once, each drawn per run (a controller tuned on
#: mismatch alone raised its gains until camera noise lost 83% of the figure-eights).
RANDOMIZE = {**{f"plant.{f}": {"scale": [0.5, 1.5]} for f in P.PLANT_FIELDS},
             "initial.pose": {"offset": [[-0.7, -0.7, -math.pi], [0.7, 0.7, math.pi]]},
             "disturbance.current.velocity": {"offset": [[-0.021, -0.021], [0.021, 0.021]]},
             "camera.noise": {"low": [0.0, 0.0, 0.0], "high": [0.003, 0.003, 0.005]}}
COST = Cost(statistic="mean", metric="ed_ss", lost_value=2 * P.LOST)
#: Training runs' simulation seeds start here (validation: tune's 1,000,000 on): the
#: protocol's draw i runs with seed i, so seeds 0.. would repeat its random forces.
TRAIN_FIRST_SEED = 2_000_000


@dataclasses.dataclass(frozen=True)
class Budget:
    """What every controller's study gets.

    Attributes
    ----------
    trials : int
        Optuna trials (the first ones random, then TPE).
    polish : int
        Trials after those, each one coordinate step from the best so far
        (`bsrtrack.experiments.tune.polish_point`).
    seeds : int
        Runs per design path and trial (each its own mismatch and pose draw).
    heldout_seeds : int
        Runs per path re-evaluating the best trial and the hand-set values.
    batch : int
        Trials per generation, evaluated in parallel.
    seed : int
        Seeds the sampler and the draws.
    """

    trials: int = 48
    polish: int = 24
    seeds: int = 24
    heldout_seeds: int = 24
    batch: int = 4
    seed: int = 0


def _value(cfg, key):
    obj = cfg
    for part in key.replace("xy.", "x.").split("."):
        obj = getattr(obj, part)
    return float(obj)


def search_space(name, cfg):
    """The `Param` list of controller ``name`` around its hand-set ``cfg``."""
    if name not in SPACES:
        raise ConfigError(f"no tuning space for controller {name!r}; known: {', '.join(SPACES)}")
    params = []
    for key in SPACES[name]:
        v0 = _value(cfg, key)
        if v0 > 0:
            lo, hi = BOUNDS.get(key, (0.0, math.inf))
            params.append(Param(f"controller.{key}", max(v0 / 4, lo), min(v0 * 4, hi), log=True))
        else:
            lo, hi = OFF_RANGES[key.split(".")[-1]]
            params.append(Param(f"controller.{key}", lo, hi))
    return tuple(params)


def study_config(name, cfg, budget=Budget()):
    """The `TuneConfig` of controller ``name`` (hand-set ``cfg``) on the design paths."""
    scenarios = tuple(P.base_scenario(p, P.DESIGN[p], "mismatch", cfg) for p in P.DESIGN)
    return TuneConfig(scenarios=scenarios, params=search_space(name, cfg), randomize=RANDOMIZE,
                      seeds=budget.seeds, first_seed=TRAIN_FIRST_SEED,
                      heldout_seeds=budget.heldout_seeds,
                      sampler="tpe", trials=budget.trials, polish=budget.polish,
                      batch=budget.batch,
                      seed=budget.seed, cost=COST)


def preset_scenario(name, overrides, note):
    """The ``tuned-<name>`` preset: the as-printed robot on the circle with the
    hand-set controller plus ``overrides`` (scenario key -> value), validated."""
    from ..scenario import apply_overrides, load_scenario, scenario_from_dict
    from .tune import _toml_value
    hand = P.controllers(tuned=False, nmpc=True)[name]
    sc = dataclasses.replace(load_scenario("adrc-plus-circle"), controller=hand)
    data = apply_overrides(sc.to_dict(), [f"{k}={_toml_value(v)}" for k, v in overrides.items()])
    data["name"] = f"tuned-{name}"
    data["description"] = f"{name}, tuned by the equal-budget search on the design paths ({note})."
    data["reading"] = ("as-printed plant and thrusters; controller from "
                       "bsrtrack.experiments.equal_budget (bsrtrack protocol --tune)")
    return scenario_from_dict(data)


def write_preset(out, name, budget=Budget()):
    """Write ``out/tuned-<name>.toml`` from the finished study in ``out/<name>``.

    The search need not beat the hand-set values: the preset is the best
    trial where its cost on the validation runs (`tune`'s re-evaluation on
    seeds and draws training never saw) is lower than the hand-set values',
    else the hand-set values.  Returns the study's summary with the choice.
    """
    from .._toml import dumps
    from ..io import atomic_write_text
    out = Path(out)
    from ..io import read_json
    res = read_json(out / name / "result.json")
    use_hand = res["baseline_heldout_cost"] <= res["heldout_cost"]
    note = (f"{budget.trials} + {budget.polish} polish trials x {budget.seeds} draws x {len(P.DESIGN)} paths; "
            f"validation cost {res['heldout_cost']:.4f} m, hand-set {res['baseline_heldout_cost']:.4f} m"
            + ("; ships the hand-set values" if use_hand else ""))
    sc = preset_scenario(name, {} if use_hand else res["best_overrides"], note)
    atomic_write_text(out / f"tuned-{name}.toml", dumps(sc.to_dict(), f"bsrtrack protocol --tune: {note}"))
    return {"train": res["best_value"], "validation": res["heldout_cost"],
            "hand_validation": res["baseline_heldout_cost"], "shipped_hand": use_hand,
            "params": res["best_params"]}


def tune_all(out, budget=Budget(), names=None, scheduler=None, workers=None, resume=False,
             progress=print, client=None):
    """Tune every protocol controller (or ``names``) with ``budget``; returns a report.

    Writes ``out/<name>/`` (the `tune` study folder) and ``out/tuned-<name>.toml``
    (`write_preset`).
    """
    from .tune import tune
    out = Path(out)
    hand = P.controllers(tuned=False, nmpc=True)
    names = list(names or hand)
    unknown = [n for n in names if n not in hand]
    if unknown:
        raise ConfigError(f"--controllers: unknown controller {unknown[0]!r}; "
                          f"known: {', '.join(hand)}")
    report = {}
    for name in names:
        t0 = time.perf_counter()
        tune(study_config(name, hand[name], budget), out / name, scheduler=scheduler,
             workers=workers, client=client, resume=resume, progress=False)
        report[name] = write_preset(out, name, budget)
        report[name]["seconds"] = time.perf_counter() - t0
        if progress:
            r = report[name]
            progress(f"  {name}: validation cost {r['hand_validation']:.4f} m hand-set, "
                     f"{r['validation']:.4f} m tuned; ships "
                     f"{'hand-set' if r['shipped_hand'] else 'tuned'} ({r['seconds']:.0f} s)")
    return report
