"""Gain tuning over a distribution of conditions: ``bsrtrack tune SPEC.toml --out DIR``.

A trial sets the searched parameters on every scenario of the spec and runs
one batch per scenario over the training runs: ``seeds`` seeds, each with
its own draw of the randomised keys (model mismatch, initial pose, current;
the same draws for every trial, so trials differ only by their parameters).
Its cost pools the runs of all scenarios, or takes the geometric mean of the
scenarios' own costs (see `Cost`).  Optuna proposes the
trials (TPE or CMA-ES) in generations of ``batch`` trials that run in
parallel as Dask tasks; the study lives in ``DIR/study.db`` (SQLite).

Reproducible and resumable: trial ``k`` is proposed by a sampler seeded from
``(seed, k)``, a generation's results are told back in trial order, so the
study depends only on the spec; after a kill, ``--resume`` finishes the
interrupted generation (asks what it had not asked, evaluates what was not
told: the parameters are in the study) and goes on, so it ends where an
uninterrupted run would.

ADRC gains can be searched in bandwidth form: ``controller.CH.wc`` (CH = x,
y or yaw) sets ``kp = wc^2``, ``kd = 2 wc`` and ``wo = k wc``, with ``k``
searched as ``controller.CH.wo_ratio`` or fixed by ``wo_ratio`` (default 4).

The best trial is re-evaluated on held-out seeds with fresh draws, next to
the base scenarios as given (the shipped gains), with the same cost.

Python API::

    from bsrtrack.experiments.tune import Param, Cost, TuneConfig, tune, evaluate
    cfg = TuneConfig(scenarios=("paper-straight-los", "paper-circle-los"),
                     params=(Param("controller.yaw.wc", 0.1, 1.5, log=True),),
                     trials=32, seeds=8)
    res = tune(cfg, "results/tune")       # -> TuneResult
    res.best_params, res.heldout_cost, res.baseline_heldout_cost, res.best_scenarios
"""

import dataclasses
import math
import time
from pathlib import Path

import numpy as np

from .._validate import show
from ..config import build, coerce, read_toml_file
from ..errors import BsrtrackError, ConfigError
from ..scenario import Scenario, load_scenario
from ..status import RunStatus

__all__ = ["Param", "Cost", "TuneConfig", "TuneResult", "tune", "evaluate", "load_tune_config",
           "bandwidth_gains", "expand_params", "cost_of", "SAMPLERS", "STATISTICS", "ACROSS"]

SAMPLERS = ("tpe", "cmaes")
STATISTICS = ("mean", "quantile", "cvar")
ACROSS = ("pooled", "geometric")
_CHANNELS = ("x", "y", "yaw")


def bandwidth_gains(wc, wo_ratio=4.0):
    """ADRC gains of closed-loop bandwidth ``wc`` [rad/s]: both poles at ``-wc``.

    ``kp = wc^2`` [1/s^2], ``kd = 2 wc`` [1/s] and the observer bandwidth
    ``wo = wo_ratio * wc`` [rad/s] (Gao's bandwidth parametrisation).
    """
    return {"kp": wc * wc, "kd": 2.0 * wc, "wo": wo_ratio * wc}


@dataclasses.dataclass(frozen=True)
class Param:
    """A searched parameter: a dotted scenario key (or ``controller.CH.wc`` /
    ``controller.CH.wo_ratio``) over ``[low, high]``, log-uniform if ``log``."""

    name: str
    low: float
    high: float
    log: bool = False

    def __post_init__(self):
        for v in (self.low, self.high):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError(f"tune.params.{self.name}: low and high must be finite "
                                  f"numbers, got {self.low!r}, {self.high!r}")
        if not self.low < self.high:
            raise ConfigError(f"tune.params.{self.name}: needs low < high, got "
                              f"{self.low!r}, {self.high!r}")
        if self.log and self.low <= 0:
            raise ConfigError(f"tune.params.{self.name}: log = true needs low > 0")


@dataclasses.dataclass(frozen=True)
class Cost:
    """The cost of a set of runs (lower is better).

    ``statistic`` of ``metric`` over the runs (``mean``, the ``level``
    quantile, or ``cvar``: the mean of the worst ``1 - level`` fraction),
    where a run that is not tracking counts as ``lost_value`` (at least),
    plus ``lost`` x the fraction of runs lost, ``effort`` x the mean control
    effort (``effort`` metric, N s) and ``saturation`` x the mean saturated
    fraction of periods.

    ``across``: ``pooled`` takes that cost over the runs of all scenarios
    together; ``geometric`` takes it per scenario and returns the geometric
    mean, so that a relative gain counts the same on a scenario tracked to a
    millimetre as on one tracked to a centimetre (pooled, the scenarios with
    the largest errors decide).
    """

    statistic: str = "mean"
    level: float = 0.9
    metric: str = "ed_ss"
    lost_value: float = 1.0
    lost: float = 0.0
    effort: float = 0.0
    saturation: float = 0.0
    across: str = "pooled"

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.type is float and (isinstance(v, bool) or not isinstance(v, (int, float))):
                raise ConfigError(f"tune.cost.{f.name} must be a number, got {v!r}")
        if self.statistic not in STATISTICS:
            raise ConfigError(f"tune.cost.statistic must be one of {', '.join(STATISTICS)}, "
                              f"got {self.statistic!r}")
        if self.across not in ACROSS:
            raise ConfigError(f"tune.cost.across must be one of {', '.join(ACROSS)}, "
                              f"got {self.across!r}")
        if not 0.0 < self.level < 1.0:
            raise ConfigError(f"tune.cost.level must be in (0, 1), got {self.level!r}")
        for name in ("lost_value", "lost", "effort", "saturation"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"tune.cost.{name} must be a number >= 0, got {v!r}")


@dataclasses.dataclass(frozen=True)
class TuneConfig:
    """A tuning problem (the ``[tune]`` spec; see the module docstring).

    Attributes
    ----------
    scenarios : tuple of str or Scenario
        The trajectories/conditions a trial runs, one batch each.
    params : tuple of Param
    randomize : dict
        Per-run draws by key: ``{"low": .., "high": ..}`` (uniform),
        ``{"scale": [a, b]}`` (the scenario's value times U[a, b]) or
        ``{"offset": [low, high]}`` (the scenario's value plus U[low, high], element
        by element for a vector key such as ``initial.pose``).
    seeds, first_seed : int
        Training runs per scenario: seeds ``first_seed ..``.
    heldout_seeds, heldout_first_seed : int
        Held-out runs per scenario (seeds that training never sees).
    sampler : {"tpe", "cmaes"}
    trials : int
        Trials the sampler proposes (all generations).
    polish : int
        Trials after those, spent on a coordinate search from the best trial
        so far (`polish_point`): the sampler's global search can stall
        short of a one-parameter improvement.
    batch : int
        Trials per generation, evaluated in parallel.
    seed : int
        Seeds the samplers and the draws.
    wo_ratio : float
        ``k`` of ``wo = k wc`` when ``controller.CH.wo_ratio`` is not searched.
    cost : Cost
    set : tuple of str
        Fixed ``KEY=VALUE`` overrides of every scenario.
    threads : int
        Numba threads per trial.
    """

    scenarios: tuple
    params: tuple
    randomize: dict = dataclasses.field(default_factory=dict)
    seeds: int = 16
    first_seed: int = 0
    heldout_seeds: int = 64
    heldout_first_seed: int = 1_000_000
    sampler: str = "tpe"
    trials: int = 48
    polish: int = 0
    batch: int = 4
    seed: int = 0
    wo_ratio: float = 4.0
    cost: Cost = dataclasses.field(default_factory=Cost)
    set: tuple = ()
    threads: int = 1

    def __post_init__(self):
        if self.sampler not in SAMPLERS:
            raise ConfigError(f"tune.sampler must be one of {', '.join(SAMPLERS)}, "
                              f"got {self.sampler!r}")
        for name, lo in (("seeds", 1), ("first_seed", 0), ("heldout_seeds", 1),
                         ("heldout_first_seed", 0), ("trials", 1), ("polish", 0), ("batch", 1),
                         ("seed", 0),
                         ("threads", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ConfigError(f"tune.{name} must be an integer >= {lo}, got {v!r}")
        w = self.wo_ratio
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not 0 < w < math.inf:
            raise ConfigError(f"tune.wo_ratio must be a number > 0, got {w!r}")
        if not self.scenarios:
            raise ConfigError("tune.scenarios needs at least one scenario")
        if not self.params:
            raise ConfigError("tune.params needs at least one parameter")
        lo, hi = self.first_seed, self.first_seed + self.seeds
        hlo, hhi = self.heldout_first_seed, self.heldout_first_seed + self.heldout_seeds
        if lo < hhi and hlo < hi:
            raise ConfigError(f"tune.heldout_first_seed: held-out seeds {hlo}..{hhi - 1} overlap "
                              f"the training seeds {lo}..{hi - 1}")
        names = [p.name for p in self.params]
        if len(set(names)) != len(names):
            raise ConfigError("tune.params: a parameter is listed twice")
        for p in self.params:
            parts = p.name.split(".")
            if parts[-1] in ("wc", "wo_ratio"):
                if len(parts) != 3 or parts[0] != "controller" or parts[1] not in _CHANNELS:
                    raise ConfigError(f"tune.params.{p.name}: bandwidth form is "
                                      "controller.CH.wc / controller.CH.wo_ratio, CH in x, y, yaw")
                if parts[-1] == "wo_ratio" and f"controller.{parts[1]}.wc" not in names:
                    raise ConfigError(f"tune.params.{p.name}: needs controller.{parts[1]}.wc")
                if parts[-1] == "wc":
                    clash = [f"controller.{parts[1]}.{g}" for g in ("kp", "kd", "wo")]
                    if set(clash) & set(names):
                        raise ConfigError(f"tune.params.{p.name}: sets kp, kd and wo; do not "
                                          f"also search {sorted(set(clash) & set(names))[0]}")


def expand_params(values, wo_ratio=4.0):
    """Scenario overrides (dotted key -> value) of searched ``values`` (name -> value),
    with the bandwidth form expanded (see `bandwidth_gains`) and ``controller.xy.KEY``
    setting the X and Y channels' ``KEY`` together."""
    out = {}
    for name, v in values.items():
        parts = name.split(".")
        if parts[-1] == "wc":
            ch = parts[1]
            k = values.get(f"controller.{ch}.wo_ratio", wo_ratio)
            for g, gv in bandwidth_gains(float(v), float(k)).items():
                out[f"controller.{ch}.{g}"] = gv
        elif len(parts) == 3 and parts[:2] == ["controller", "xy"]:
            for ch in ("x", "y"):  # X and Y share the gain
                out[f"controller.{ch}.{parts[2]}"] = v
        elif parts[-1] != "wo_ratio":
            out[name] = v
    return out


# --- evaluation -----------------------------------------------------------------

def _base_scenarios(cfg):
    out = []
    for s in cfg.scenarios:
        if isinstance(s, Scenario):
            if cfg.set:
                from ..scenario import apply_overrides, scenario_from_dict
                s = scenario_from_dict(apply_overrides(s.to_dict(), list(cfg.set)))
            out.append(s)
        else:
            try:
                out.append(load_scenario(s, list(cfg.set)))
            except ConfigError as exc:
                raise ConfigError(f"tune.scenarios: {exc}") from None
    return out


def _get(scenario, key):
    obj = scenario
    for part in key.split("."):
        if not dataclasses.is_dataclass(obj) or not hasattr(obj, part):
            raise ConfigError(f"tune.randomize.{key}: no such scenario key")
        obj = getattr(obj, part)
    return obj


def _draws(cfg, scenario, index, n, salt):
    """Per-run values of the randomised keys for scenario ``index`` (deterministic)."""
    rng = np.random.default_rng([cfg.seed, index, salt])
    out = {}
    for key, d in sorted(cfg.randomize.items()):
        base = np.asarray(_get(scenario, key), dtype=float)
        shape = (n,) + base.shape
        if "scale" in d:
            a, b = d["scale"]
            out[key] = base * rng.uniform(a, b, shape)
        elif "offset" in d:
            lo, hi = _offset_bounds(d, base.shape)
            out[key] = base + lo + (hi - lo) * rng.random(shape)
        else:
            lo = np.broadcast_to(np.asarray(d["low"], float), base.shape)
            hi = np.broadcast_to(np.asarray(d["high"], float), base.shape)
            out[key] = lo + (hi - lo) * rng.random(shape)
    return out


def _offset_bounds(d, shape):
    """``(low, high)`` of an ``offset`` draw, broadcast to the key's ``shape``."""
    lo, hi = d["offset"]
    return (np.broadcast_to(np.asarray(lo, float), shape),
            np.broadcast_to(np.asarray(hi, float), shape))


def _run_set(cfg, which):
    """``(scenarios, seeds, draws)`` of the training or held-out runs."""
    scenarios = _base_scenarios(cfg)
    if which == "train":
        seeds, salt = cfg.first_seed + np.arange(cfg.seeds), 0
    elif which == "heldout":
        seeds, salt = cfg.heldout_first_seed + np.arange(cfg.heldout_seeds), 1
    else:
        raise ValueError(f"which must be 'train' or 'heldout', got {which!r}")
    draws = [_draws(cfg, sc, i, len(seeds), salt) for i, sc in enumerate(scenarios)]
    return scenarios, seeds.astype(np.int64), draws


def _lost(batch):
    status = getattr(batch, "status", None)
    if status is not None:
        return np.asarray(status) != RunStatus.TRACKING
    return ~(np.asarray(batch.success, bool) & np.asarray(batch.metrics["converged"], bool))


def cost_of(cost, metric, lost, effort=None, saturated=None):
    """The `Cost` of runs with metric values ``metric`` and lost flags ``lost``."""
    m = np.asarray(metric, dtype=float).copy()
    lost = np.asarray(lost, dtype=bool)
    bad = lost | ~np.isfinite(m)
    m[bad] = np.maximum(np.where(np.isfinite(m[bad]), m[bad], cost.lost_value), cost.lost_value)
    if cost.statistic == "mean":
        c = m.mean()
    elif cost.statistic == "quantile":
        c = np.quantile(m, cost.level)
    else:  # cvar: mean of the worst (1 - level) fraction, at least one run
        k = max(1, int(math.ceil((1.0 - cost.level) * len(m))))
        c = np.sort(m)[-k:].mean()
    c += cost.lost * bad.mean()
    if cost.effort:
        c += cost.effort * np.nanmean(effort)
    if cost.saturation:
        c += cost.saturation * np.nanmean(saturated)
    return float(c)


class _Runs:
    """What the cost needs of a batch, for controllers that run one `simulate` per run."""

    def __init__(self, results):
        names = results[0].metrics.keys()
        self.metrics = {k: np.array([np.nan if r.metrics[k] is None else r.metrics[k]
                                     for r in results], dtype=float) for k in names}
        self.success = np.array([r.success for r in results])
        if all(hasattr(r, "status") for r in results):
            self.status = np.array([r.status for r in results])


def _run_runs(sc, seeds, over, threads):
    """`simulate_batch` for compiled controllers; one `simulate` per run for the others
    (the NMPC), each run's scenario built through the scenario file's validation."""
    from ..batch import simulate_batch
    if sc.controller.compiled:
        return simulate_batch(sc, seeds, over, threads=threads)
    from ..scenario import apply_overrides, scenario_from_dict
    from ..simulation import simulate
    base = sc.to_dict()
    out = []
    for i, seed in enumerate(seeds):
        items = [f"{k}={_toml_value(v[i])}" for k, v in over.items()]
        out.append(simulate(scenario_from_dict(apply_overrides(base, items)), seed=int(seed),
                            record_every=0))
    return _Runs(out)


def _evaluate_sets(cfg, overrides, scenarios, seeds, draws):
    from .cluster import run_locked
    n = len(seeds)
    parts = {"metric": [], "lost": [], "effort": [], "saturated": []}
    per = []
    for sc, dr in zip(scenarios, draws, strict=True):
        over = {k: np.broadcast_to(np.asarray(v, float), (n,) + np.shape(v)) for k, v in
                overrides.items()}
        over.update(dr)
        batch = run_locked(_run_runs, sc, seeds, over, cfg.threads)
        m = np.asarray(batch.metrics[cfg.cost.metric], float)
        lost = _lost(batch)
        parts["metric"].append(m)
        parts["lost"].append(lost)
        parts["effort"].append(batch.metrics["effort"])
        parts["saturated"].append(batch.metrics["saturated_fraction"])
        finite = m[np.isfinite(m)]
        per.append({"scenario": sc.name, "runs": n, "lost": float(lost.mean()),
                    "median": float(np.median(finite)) if finite.size else None,
                    "p95": float(np.quantile(finite, 0.95)) if finite.size else None,
                    "max": float(finite.max()) if finite.size else None,
                    "cost": cost_of(cfg.cost, m, lost, batch.metrics["effort"],
                                    batch.metrics["saturated_fraction"])})
    if cfg.cost.across == "geometric":
        # Every cost is >= 0; a scenario at exactly 0 would zero the product.
        logs = [math.log(max(p["cost"], 1e-12)) for p in per]
        return math.exp(sum(logs) / len(logs)), per
    cat = {k: np.concatenate(v) for k, v in parts.items()}
    return cost_of(cfg.cost, cat["metric"], cat["lost"], cat["effort"], cat["saturated"]), per


def evaluate(cfg, values=None, which="train"):
    """Cost of searched-parameter ``values`` (None: the scenarios as given).

    Returns ``(cost, per_scenario)`` where ``per_scenario`` lists, for each
    scenario, its runs' cost, median / p95 / max of the metric and fraction lost.
    """
    scenarios, seeds, draws = _run_set(cfg, which)
    return _evaluate_sets(cfg, expand_params(values or {}, cfg.wo_ratio), scenarios, seeds, draws)


def _trial_task(cfg, overrides, scenarios, seeds, draws):
    return _evaluate_sets(cfg, overrides, scenarios, seeds, draws)


def _check_params(cfg, scenarios):
    """Both ends of every range through the runs' own validation (one-period runs)."""
    from .sweep import one_period
    for sc in scenarios:
        tiny = one_period(sc)
        for end in ("low", "high"):
            values = {p.name: getattr(p, end) for p in cfg.params}
            over = expand_params(values, cfg.wo_ratio)
            over = {k: np.asarray([v], float) for k, v in over.items()}
            for key, d in cfg.randomize.items():
                base = np.asarray(_get(sc, key), dtype=float)
                if "scale" in d:
                    v = base * d["scale"][0 if end == "low" else 1]
                elif "offset" in d:
                    v = base + _offset_bounds(d, base.shape)[0 if end == "low" else 1]
                else:
                    v = np.broadcast_to(np.asarray(d[end], float), base.shape)
                over[key] = np.asarray([v], float)
            try:
                _run_runs(tiny, np.zeros(1, dtype=np.int64), over, None)
            except ConfigError as exc:
                raise ConfigError(f"tune: {sc.name}, parameters at their {end} ends: {exc}") \
                    from None


# --- the study ------------------------------------------------------------------

@dataclasses.dataclass
class TuneResult:
    """Outcome of `tune`.

    Attributes
    ----------
    best_params : dict
        Searched parameters of the best trial (name -> value).
    best_overrides : dict
        The scenario keys they set (bandwidth form expanded).
    best_value : float
        Its training cost.
    heldout_cost, baseline_heldout_cost : float
        Cost of the best parameters and of the scenarios as given, on the
        held-out runs.
    heldout, baseline_heldout : list of dict
        Per-scenario statistics on the held-out runs.
    best_scenarios : list of Path
        One scenario TOML per scenario, with the best parameters.
    trials : int
        Completed trials.
    study_path : Path
    """

    best_params: dict
    best_overrides: dict
    best_value: float
    heldout_cost: float
    baseline_heldout_cost: float
    heldout: list
    baseline_heldout: list
    best_scenarios: list
    trials: int
    study_path: Path

    def describe(self):
        """A few lines for the terminal."""
        lines = [f"best of {self.trials} trials: training cost {self.best_value:.5g}"]
        lines += [f"  {k} = {v:.6g}" for k, v in self.best_params.items()]
        lines.append(f"held-out cost {self.heldout_cost:.5g} (as given: "
                     f"{self.baseline_heldout_cost:.5g})")
        return "\n".join(lines)


def _sampler(cfg, number):
    import optuna
    seed = int(np.random.SeedSequence([cfg.seed, number]).generate_state(1)[0])
    if cfg.sampler == "tpe":
        return optuna.samplers.TPESampler(seed=seed, multivariate=True, constant_liar=True,
                                          n_startup_trials=max(8, 2 * len(cfg.params)))
    try:
        import cmaes  # noqa: F401  (Optuna's CMA-ES sampler needs it)
    except ImportError:
        raise BsrtrackError('tune.sampler = "cmaes" needs the cmaes package: '
                            'pip install "bsrtrack[sweep]"') from None
    return optuna.samplers.CmaEsSampler(seed=seed, n_startup_trials=0, warn_independent_sampling=False)


def _distributions(cfg):
    import optuna
    return {p.name: optuna.distributions.FloatDistribution(p.low, p.high, log=p.log)
            for p in cfg.params}


def _config_record(cfg):
    d = dataclasses.asdict(cfg)
    d["scenarios"] = [s.to_dict() if isinstance(s, Scenario) else s for s in cfg.scenarios]
    from ..io import json_dumps, json_loads
    return json_loads(json_dumps(d, default=str))


def _prepare(out, cfg, resume, write):
    """Refuse an ``out`` this run cannot use; with ``write``, record a new run there."""
    from ..io import atomic_write_json
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise BsrtrackError(f"--out {out} exists and is not a folder")
    record = _config_record(cfg)
    record["base_scenarios"] = [s.to_dict() for s in _base_scenarios(cfg)]
    meta = out / "tune.json"
    if meta.is_file():
        if not resume:
            raise BsrtrackError(f"{out} already holds a tuning run; pass --resume to continue it "
                                "or choose another --out")
        from ..io import read_json
        from .sweep import _first_difference
        old = read_json(meta)
        d = _first_difference(old, record)
        if d:
            raise BsrtrackError(f"{out} holds a different tuning run (differs at {d[0]}: "
                                f"{d[1]!r} there, {d[2]!r} now); resume it with its own spec or "
                                "choose another --out")
    elif resume:
        raise BsrtrackError(f"--resume: {out} holds no tuning run to resume (no tune.json)")
    elif write:
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_json(meta, record)
    return out


def tune(cfg, out, *, scheduler=None, workers=None, client=None, resume=False, progress=True,
         plots=True):
    """Tune ``cfg.params`` (see the module docstring); returns a `TuneResult`.

    Parameters
    ----------
    cfg : TuneConfig, str or Path
        The problem, or a path to its TOML spec.
    out : str or Path
        Output folder: ``study.db``, ``tune.json``, ``result.json``,
        ``best-NAME.toml``, ``trials.csv``, ``summary.md``, ``convergence.png``.
    scheduler, workers, client :
        Where trials run: a scheduler address, a local cluster of
        ``workers`` processes (default), or an open `distributed.Client`.
    resume : bool
        Continue the study in ``out``.
    """
    if not isinstance(cfg, TuneConfig):
        cfg = load_tune_config(cfg)
    from ..io import writer_lock
    with writer_lock(out):  # one writer at a time (the study is written in place)
        return _tune(cfg, out, scheduler, workers, client, resume, progress, plots)


def _tune(cfg, out, scheduler, workers, client, resume, progress, plots):
    import optuna
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    scenarios, seeds, draws = _run_set(cfg, "train")
    _check_params(cfg, scenarios)
    out = _prepare(out, cfg, resume, write=False)
    dists = _distributions(cfg)
    from .._progress import bar as progress_bar
    from .cluster import open_client
    t0 = time.perf_counter()
    with open_client(scheduler, workers, quiet=client is not None, client=client) as cl:
        # Only now, with a cluster to run on, does the folder change.
        _prepare(out, cfg, resume, write=True)
        # One storage object: opening the SQLite URL again costs ~0.5 s (schema checks).
        storage = optuna.storages.RDBStorage(f"sqlite:///{(out / 'study.db').resolve()}")
        study = optuna.create_study(study_name="bsrtrack-tune", storage=storage,
                                    direction="minimize", load_if_exists=True)
        done = _completed(study)
        total = cfg.trials + cfg.polish
        bar = progress_bar(total=total, initial=min(done, total), unit="trial",
                           quiet=not progress, desc="tune")
        try:
            while True:
                study, numbers, params = _fill_generation(cfg, study, storage, dists)
                if not numbers:
                    break
                futs = [cl.submit(_trial_task, cfg, expand_params(p, cfg.wo_ratio), scenarios,
                                  seeds, draws, pure=False) for p in params]
                for num, (value, _) in zip(numbers, cl.gather(futs), strict=True):
                    study.tell(num, value)  # in trial order: the study is reproducible
                bar.update(len(numbers))
        finally:
            bar.close()
        best = study.best_trial
        best_params = dict(best.params)
        (ho, ho_per), (base, base_per) = cl.gather(
            [cl.submit(_heldout_task, cfg, v, pure=False) for v in (best_params, None)])
    res = TuneResult(best_params=best_params, best_overrides=expand_params(best_params,
                                                                           cfg.wo_ratio),
                     best_value=float(best.value), heldout_cost=ho, baseline_heldout_cost=base,
                     heldout=ho_per, baseline_heldout=base_per, best_scenarios=[],
                     trials=_completed(study), study_path=out / "study.db")
    _write_outputs(out, cfg, study, res, plots, time.perf_counter() - t0)
    return res


def _fill_generation(cfg, study, storage, dists):
    """Ask the trials of the current generation; returns ``(study, numbers, params)`` of
    every trial to evaluate (none when the study is complete).

    Generation ``g`` is trials ``g * batch ..``; each trial is asked of a sampler seeded
    from ``(seed, trial number)``, with the same trials complete and pending as in an
    uninterrupted run, so a resumed study proposes the same points.  Trials from
    ``cfg.trials`` on are the polish's (`polish_point`, from the trials before the
    generation), enqueued with their parameters fixed.
    """
    import optuna
    for t in study.get_trials(deepcopy=False):
        if t.state == optuna.trial.TrialState.RUNNING and set(t.params) != set(dists):
            # Killed inside an ask, with its parameters only partly written: it cannot be
            # evaluated, so it fails and a new trial takes its place.  (A resumed study
            # then differs from an uninterrupted one from this trial on; a kill during
            # an evaluation, the usual case, leaves it equal.)
            storage.set_trial_state_values(t._trial_id, optuna.trial.TrialState.FAIL)
    trials = study.get_trials(deepcopy=False)
    n = len(trials)
    total = cfg.trials + cfg.polish
    running = [t for t in trials if t.state == optuna.trial.TrialState.RUNNING]
    if n % cfg.batch:  # killed while asking: finish the generation's asks
        target = min(total, n + cfg.batch - n % cfg.batch)
    elif running:  # killed before every result was told
        target = n
    else:
        target = min(total, n + cfg.batch)
    first = n - n % cfg.batch  # the generation's first trial
    done = [(t.number, t.value, t.params) for t in trials
            if t.state == optuna.trial.TrialState.COMPLETE and t.number < first]
    for number in range(n, target):
        study = optuna.load_study(study_name="bsrtrack-tune", storage=storage,
                                  sampler=_sampler(cfg, number))
        if number >= cfg.trials:
            study.enqueue_trial(polish_point(cfg.params, done, number - cfg.trials))
        study.ask(dists)
    todo = [t for t in study.get_trials(deepcopy=False)
            if t.state == optuna.trial.TrialState.RUNNING]
    todo.sort(key=lambda t: t.number)
    return study, [t.number for t in todo], [t.params for t in todo]


def polish_point(params, done, j):
    """Polish trial ``j``'s parameters: one coordinate step from the best trial.

    The moves from the best of ``done`` (``(number, cost, params)`` of the
    completed trials; ties go to the earlier trial) come in cycles of
    ``2 len(params)``: parameter ``i`` up, then down, by a factor of
    ``2^(1/2^c)`` on a log scale or ``(high - low) / 8 / 2^c`` on a linear
    one in cycle ``c``, within ``[low, high]``: a pattern search whose step
    halves every cycle (in log terms for a log parameter).  A move that the
    bounds cut to no move at all is skipped; trial ``j`` takes the ``j``-th
    move that changes the point.
    """
    if not done:
        raise ConfigError("tune.polish: needs at least one completed trial before it")
    _, _, best = min(done, key=lambda d: (d[1], d[0]))
    found, move = -1, 0
    while True:
        cycle, step = divmod(move, 2 * len(params))
        p = params[step // 2]
        sign = 1.0 if step % 2 == 0 else -1.0
        v0 = float(best[p.name])
        v = v0 * 2.0 ** (sign / 2.0 ** cycle) if p.log else (
            v0 + sign * (p.high - p.low) / 8.0 / 2.0 ** cycle)
        v = min(max(v, p.low), p.high)
        found += v != v0  # each parameter moves at least one way (low < high)
        if found == j:
            return {**best, p.name: v}
        move += 1


def _heldout_task(cfg, values):
    return evaluate(cfg, values, "heldout")


def _completed(study):
    import optuna
    return sum(t.state == optuna.trial.TrialState.COMPLETE
               for t in study.get_trials(deepcopy=False))


def _write_outputs(out, cfg, study, res, plots, elapsed):
    import optuna

    from .._toml import dumps as to_toml
    from ..io import atomic_write_json, atomic_write_text
    from ..scenario import apply_overrides, scenario_from_dict
    header_params = ", ".join(f"{k} = {v:.6g}" for k, v in res.best_params.items())
    for sc in _base_scenarios(cfg):
        items = [f"{k}={_toml_value(v)}" for k, v in res.best_overrides.items()]
        tuned = scenario_from_dict(apply_overrides(sc.to_dict(), items))
        data = tuned.to_dict()
        data["name"] = f"{sc.name}-tuned"
        data["description"] = f"{sc.description} Gains tuned by bsrtrack tune."
        data["reading"] = f"{sc.name} with tuned {header_params}"
        path = out / f"best-{sc.name.replace('/', '-')}.toml"  # a protocol cell: path/cond
        atomic_write_text(path, to_toml(data, f"bsrtrack tune: best of {res.trials} trials "
                                              f"({cfg.sampler}, seed {cfg.seed})\n{header_params}"))
        res.best_scenarios.append(path)
    trials = [t for t in study.get_trials(deepcopy=False)
              if t.state == optuna.trial.TrialState.COMPLETE]
    names = [p.name for p in cfg.params]
    rows = ["number,value," + ",".join(names)]
    rows += [f"{t.number},{t.value!r}," + ",".join(repr(t.params[n]) for n in names)
             for t in trials]
    atomic_write_text(out / "trials.csv", "\n".join(rows) + "\n")
    atomic_write_json(out / "result.json", {
        "best_params": res.best_params, "best_overrides": res.best_overrides,
        "best_value": res.best_value, "best_trial": study.best_trial.number,
        "heldout_cost": res.heldout_cost, "baseline_heldout_cost": res.baseline_heldout_cost,
        "heldout": res.heldout, "baseline_heldout": res.baseline_heldout,
        "trials": res.trials, "best_scenarios": [p.name for p in res.best_scenarios]})
    md = [f"# Tuning: {', '.join(s if isinstance(s, str) else s.name for s in cfg.scenarios)}",
          "", f"{res.trials} trials ({cfg.sampler}"
          + (f" then {cfg.polish} of coordinate polish" if cfg.polish else "")
          + f", seed {cfg.seed}, {cfg.batch} per generation), {cfg.seeds} training seeds per scenario; cost: {cfg.cost.statistic}"
          + (f" (level {cfg.cost.level})" if cfg.cost.statistic != "mean" else "")
          + (", geometric mean over scenarios" if cfg.cost.across == "geometric" else "")
          + f" of {cfg.cost.metric}, lost runs count {cfg.cost.lost_value}, + {cfg.cost.lost} x "
          f"fraction lost, + {cfg.cost.effort} x effort, + {cfg.cost.saturation} x saturated "
          f"fraction. {elapsed:.0f} s in this invocation.", "",
          "| parameter | best |", "|---|---|"]
    md += [f"| {k} | {v:.6g} |" for k, v in res.best_params.items()]
    md += ["", f"Held-out ({cfg.heldout_seeds} seeds per scenario from "
           f"{cfg.heldout_first_seed}, fresh draws):", "",
           f"| | cost | scenario | median {cfg.cost.metric} | p95 | max | lost |",
           "|---|---|---|---|---|---|---|"]
    for label, total, per in (("tuned", res.heldout_cost, res.heldout),
                              ("as given", res.baseline_heldout_cost, res.baseline_heldout)):
        for s in per:
            md.append(f"| {label} | {total:.5g} | {s['scenario']} | {_fmt(s['median'])} | "
                      f"{_fmt(s['p95'])} | {_fmt(s['max'])} | {s['lost']:.3f} |")
    if plots and trials:
        _plot_convergence(out / "convergence.png", trials)
        md += ["", "![convergence](convergence.png)"]
    atomic_write_text(out / "summary.md", "\n".join(md) + "\n")


def _fmt(v):
    return "-" if v is None else f"{v:.4g}"


def _toml_value(v):
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(repr(float(x)) for x in np.ravel(v)) + "]"
    return repr(float(v))


def _plot_convergence(path, trials):
    from ..io import atomic_savefig
    from ..plots import _plt
    plt = _plt()
    x = np.array([t.number for t in trials])
    y = np.array([t.value for t in trials])
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    fig.subplots_adjust(left=0.14, right=0.97, top=0.92, bottom=0.13)
    ax.plot(x, y, ".", alpha=0.6, label="trial")
    ax.plot(x, np.minimum.accumulate(y), "-", label="best so far")
    ax.set_yscale("log" if np.all(y > 0) else "linear")
    ax.set_xlabel("trial")
    ax.set_ylabel("training cost")
    ax.legend()
    atomic_savefig(fig, path, dpi=90)
    plt.close(fig)


# --- the spec file --------------------------------------------------------------

def load_tune_config(path):
    """Parse a tuning spec TOML (``[tune]``, ``[tune.params]``, ``[tune.randomize]``,
    ``[tune.cost]``) into a `TuneConfig`.

    Read by `bsrtrack.config.build`, like a scenario: a wrong key or type
    gives the same one-line `ConfigError` naming the full key.
    """
    path = Path(path)
    data = read_toml_file(path, "tuning spec")
    if set(data) != {"tune"}:
        raise ConfigError(f"{path}: a tuning spec has one table [tune]")
    base = path.resolve().parent

    def special(cls, name, value, key):
        if cls is not TuneConfig:
            return NotImplemented
        if name == "scenarios":
            scen = [value] if isinstance(value, str) else value
            if not isinstance(scen, list) or not scen or not all(isinstance(x, str) for x in scen):
                raise ConfigError(f"{key} must be a list of scenario names or paths, got "
                                  f"{show(value)}")
            return tuple(str(base / x) if x.endswith(".toml") and not Path(x).is_absolute()
                         else x for x in scen)
        if name == "params":
            if not isinstance(value, dict):
                raise ConfigError(f"{key} must be a table of {{ low = .., high = .. }}")
            params = []
            for pname, d in value.items():
                if (not isinstance(d, dict) or set(d) - {"low", "high", "log"}
                        or not {"low", "high"} <= set(d)):
                    raise ConfigError(f"{key}.{pname} must be {{ low = .., high = .. }} "
                                      "with optional log = true")
                params.append(Param(pname, d["low"], d["high"], bool(d.get("log", False))))
            return tuple(params)
        if name == "randomize":
            if not isinstance(value, dict):
                raise ConfigError(f"{key} must be a table of draws by key")
            for rkey, d in value.items():
                ok = isinstance(d, dict) and (set(d) in ({"scale"}, {"offset"}, {"low", "high"}))
                for form in ("scale", "offset"):
                    if ok and form in d:
                        ok = isinstance(d[form], list) and len(d[form]) == 2 and all(
                            isinstance(x, (int, float, list)) and not isinstance(x, bool)
                            for x in d[form])
                if not ok:
                    raise ConfigError(f"{key}.{rkey} must be {{ low = .., high = .. }}, "
                                      "{ scale = [a, b] } or { offset = [low, high] }")
            return value
        if name == "set":
            return coerce(value, tuple[str, ...], key)
        return NotImplemented

    return build(TuneConfig, data["tune"], "tune", special)
