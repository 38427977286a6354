"""Parameter sweeps on Dask: ``bsrtrack sweep SPEC.toml --out DIR``.

A spec names a base scenario and the keys to vary::

    [sweep]
    scenario = "adrc-plus-circle"   # a shipped name or a path (relative to the spec)
    set = ["simulation.duration=60"]  # fixed overrides of the base (optional)
    seeds = 20                      # runs per point: seeds first_seed .. first_seed + 19
    first_seed = 0                  # (optional) the same seeds at every point
    sampler = "grid"                # grid, random, sobol, latin
    points = 200                    # for random / sobol / latin
    seed = 0                        # seeds the sampler
    chunk = 2000                    # runs per Dask task (default: n / 64 within 50 .. 2000)
    [sweep.vary]
    "plant.m11" = [2.0, 4.0, 6.0]                  # list: grid levels (samplers: one of them)
    "plant.d22" = { low = 4.0, high = 12.0 }       # range: samplers (grid: add num = 5)
    "disturbance.current.velocity" = [[0.0, 0.0], [0.02, 0.0]]

The sweep's runs are points x seeds, numbered point-major (run ``r`` is
point ``r // seeds``, seed ``first_seed + r % seeds``).  They are cut into
chunks of ``chunk`` consecutive runs; each chunk is one `simulate_batch` on a
Dask worker and its rows (run, point, seed, the varied values, every metric,
status) are written by the client atomically as ``DIR/runs/chunk-NNNNNN.parquet``.
``DIR/sweep.json`` holds the spec and the resolved base scenario (and
``DIR/spec.toml`` the spec as written), ``DIR/plan.parquet`` the resolved runs, so ``--resume`` checks it continues the
same sweep and runs only the chunks whose file is missing.  A chunk whose
worker dies is re-run by Dask; a chunk is one file, so no run is counted twice.
Vector keys (``initial.pose``, currents) become one column per component,
``key[i]``.
"""

import dataclasses
import hashlib
import itertools
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from .._validate import choice, integer
from ..config import MAX_SEED, build, read_toml_file
from ..errors import BsrtrackError, ConfigError
from ..io import writer_lock
from ..scenario import load_scenario

__all__ = ["SweepSpec", "VaryKey", "Plan", "load_sweep_spec", "plan_sweep", "run_sweep",
           "SAMPLERS"]

SAMPLERS = ("grid", "random", "sobol", "latin")
_FORMAT = 1  # version of the files in DIR


@dataclasses.dataclass(frozen=True)
class VaryKey:
    """One varied key: grid ``values`` or a ``low``/``high`` range (``num`` grid levels).

    ``size`` is the number of components (1 for a scalar key) and ``kind``
    the type of the scenario field (``float``, ``int``, ``bool`` or
    ``tuple``).
    """

    key: str
    kind: type
    size: int
    values: tuple = None
    low: tuple = None
    high: tuple = None
    log: bool = False
    num: int = None

    @property
    def columns(self):
        """Parquet column names of this key."""
        return [self.key] if self.kind is not tuple else [f"{self.key}[{i}]"
                                                          for i in range(self.size)]


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep spec (see the module docstring); ``data`` is the raw table."""

    scenario: str
    set: tuple
    seeds: int
    first_seed: int
    sampler: str
    points: int
    seed: int
    chunk: int
    vary: tuple
    metric: str
    data: dict
    source: str = "spec"

    def base_scenario(self):
        """The base scenario with the spec's fixed overrides."""
        return load_scenario(self.scenario, list(self.set))


@dataclasses.dataclass(frozen=True)
class SweepTable:
    """The ``[sweep]`` table of a spec file, as written (see the module docstring).

    Attributes
    ----------
    scenario : str
        The base scenario: a shipped name or a ``.toml`` path (relative to the spec).
    set : tuple of str
        Fixed ``KEY=VALUE`` overrides of the base scenario.
    seeds, first_seed : int
        Runs per point, with seeds ``first_seed ..``.
    sampler : {"grid", "random", "sobol", "latin"}
    points : int or None
        Points drawn by a random, Sobol or Latin-hypercube sampler (not a grid).
    seed : int
        Seed of the sampler.
    chunk : int or None
        Runs per task (default: chosen from the cluster).
    vary : dict
        Key -> list of values, or ``{ low, high }`` range (``log``, ``num``).
    metric : str
        The metric the report maps.
    """

    scenario: str = ""
    set: tuple[str, ...] = ()
    seeds: int = 1
    first_seed: int = 0
    sampler: str = "grid"
    points: int | None = None
    seed: int = 0
    chunk: int | None = None
    vary: dict = dataclasses.field(default_factory=dict)
    metric: str = "ed_ss"

    def __post_init__(self):
        if not self.scenario:
            raise ConfigError("SweepTable.scenario must name a shipped scenario or a .toml path")
        choice(self, "sampler", SAMPLERS)
        integer(self, "seeds", 1, MAX_SEED)
        for name in ("first_seed", "seed"):
            integer(self, name, 0, MAX_SEED)
        if self.chunk is not None:
            integer(self, "chunk", 1, MAX_SEED)
        if self.points is not None:
            integer(self, "points", 1, MAX_SEED)


def _err(source, key, msg):
    return ConfigError(f"{source}: {key}: {msg}")


def _numbers(source, key, v, size):
    """A scalar (size 0) or a list of ``size`` numbers, as a tuple of floats."""
    items = v if isinstance(v, list) else [v]
    if (size and (not isinstance(v, list) or len(v) != size)) or (not size and isinstance(v, list)):
        want = f"a list of {size} numbers" if size else "a number"
        raise _err(source, f'sweep.vary."{key}"', f"each value must be {want}, got {v!r}")
    for x in items:
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise _err(source, f'sweep.vary."{key}"', f"values must be finite numbers, got {v!r}")
    return tuple(float(x) for x in items)


def _field(scenario, key, source):
    """Type and size of the scenario field at dotted ``key``."""
    obj = scenario
    for part in key.split("."):
        if not dataclasses.is_dataclass(obj) or part not in {f.name for f in dataclasses.fields(obj)}:
            raise _err(source, f'sweep.vary."{key}"', "no such scenario key (valid: dotted keys "
                       "of the scenario file, e.g. plant.m11, controller.yaw.kp)")
        obj = getattr(obj, part)
    if isinstance(obj, bool):
        return bool, 1
    if isinstance(obj, int):
        return int, 1
    if isinstance(obj, float):
        return float, 1
    if isinstance(obj, tuple) and all(isinstance(x, float) for x in obj):
        return tuple, len(obj)
    raise _err(source, f'sweep.vary."{key}"', f"cannot be varied (a {type(obj).__name__}); "
               "vary numbers, booleans or number lists")


def _vary_key(source, key, v, scenario, sampler):
    kind, size = _field(scenario, key, source)
    vsize = size if kind is tuple else 0
    name = f'sweep.vary."{key}"'
    if isinstance(v, list):
        if not v:
            raise _err(source, name, "needs at least one value")
        if kind is bool:
            if not all(isinstance(x, bool) for x in v):
                raise _err(source, name, f"values must be true or false, got {v!r}")
            values = tuple(v)
        elif kind is int:
            if not all(isinstance(x, int) and not isinstance(x, bool) for x in v):
                raise _err(source, name, f"values must be integers, got {v!r}")
            values = tuple(v)
        else:
            values = tuple(_numbers(source, key, x, vsize) for x in v)
            values = tuple(x[0] for x in values) if kind is float else values
        return VaryKey(key, kind, size, values=values)
    if isinstance(v, dict):
        unknown = set(v) - {"low", "high", "log", "num"}
        if unknown or "low" not in v or "high" not in v:
            raise _err(source, name, "a range is { low = ..., high = ... } with optional "
                       "log = true and num = N (grid levels)")
        if kind is bool:
            raise _err(source, name, "a boolean takes a list of values, not a range")
        low, high = _numbers(source, key, v["low"], vsize), _numbers(source, key, v["high"], vsize)
        if any(a > b for a, b in zip(low, high, strict=True)):
            raise _err(source, name, f"low must be <= high, got {v['low']!r} > {v['high']!r}")
        log = v.get("log", False)
        if not isinstance(log, bool):
            raise _err(source, name, f"log must be true or false, got {log!r}")
        if log and min(low) <= 0:
            raise _err(source, name, "log = true needs low > 0")
        num = v.get("num")
        if sampler == "grid":
            if num is None or isinstance(num, bool) or not isinstance(num, int) or num < 1:
                raise _err(source, name, "a range on a grid needs num = N >= 1 levels "
                           "(or give a list of values)")
            if kind is tuple:
                raise _err(source, name, "a grid over a vector key takes a list of values")
        elif num is not None:
            raise _err(source, name, f"num applies to the grid sampler, not {sampler!r}")
        return VaryKey(key, kind, size, low=low, high=high, log=log, num=num)
    raise _err(source, name, f"must be a list of values or a {{ low, high }} range, got {v!r}")


def load_sweep_spec(path_or_dict, source=None):
    """Parse and validate a sweep spec (a TOML path, or the parsed dict).

    Every mistake raises `ConfigError` with one line naming the key.
    """
    if isinstance(path_or_dict, dict):
        data, base_dir = path_or_dict, Path.cwd()
        source = source or "spec"
    else:
        path = Path(path_or_dict)
        source = source or str(path)
        data = read_toml_file(path, "sweep spec")
        base_dir = path.resolve().parent
    if set(data) != {"sweep"}:
        extra = sorted(set(data) - {"sweep"})
        raise ConfigError(f"{source}: a sweep spec has one table [sweep]"
                          + (f"; unknown {extra[0]!r}" if extra else ""))
    t = data["sweep"]
    tab = build(SweepTable, t, "sweep")
    scen = tab.scenario
    if scen.endswith(".toml") and not Path(scen).is_absolute():
        scen = str(base_dir / scen)
    overrides = list(tab.set)
    sampler = tab.sampler
    if sampler == "grid":
        if tab.points is not None:
            raise _err(source, "sweep.points", "applies to random, sobol and latin; a grid has "
                       "the product of its levels")
        points = 0
    else:
        if tab.points is None:
            raise ConfigError("sweep.points is required for the random, sobol and latin samplers")
        points = tab.points
    metric = tab.metric
    vary = tab.vary
    if not vary:
        raise _err(source, "sweep.vary", "needs at least one key to vary")
    try:
        scenario = load_scenario(scen, overrides)
    except ConfigError as exc:
        raise ConfigError(f"{source}: sweep.scenario: {exc}") from None
    keys = tuple(_vary_key(source, k, v, scenario, sampler) for k, v in vary.items())
    spec = SweepSpec(scenario=scen, set=tuple(overrides), seeds=tab.seeds,
                     first_seed=tab.first_seed, sampler=sampler, points=points, seed=tab.seed,
                     chunk=tab.chunk or 0, vary=keys,
                     metric=metric,
                     data=data, source=source)
    _check_values(spec, scenario)
    return spec


def one_period(scenario):
    """``scenario`` cut to one control period: runs its overrides through the batch
    engine's validation at no cost."""
    sim = dataclasses.replace(scenario.simulation, duration=scenario.simulation.period,
                              steady_window=scenario.simulation.period)
    return dataclasses.replace(scenario, simulation=sim)


def _check_values(spec, scenario):
    """Every grid value and range end through `simulate_batch`'s own validation,
    on a one-period run, so a bad value is refused before the sweep starts."""
    from ..batch import simulate_batch
    tiny = one_period(scenario)
    for vk in spec.vary:
        vals = list(vk.values) if vk.values is not None else [vk.low, vk.high]
        if vk.values is None and vk.kind is float:
            vals = [v[0] for v in vals]
        elif vk.values is None and vk.kind is int:
            vals = [int(round(v[0])) for v in vals]
        try:
            simulate_batch(tiny, np.zeros(len(vals), dtype=np.int64), {vk.key: np.array(vals)})
        except ConfigError as exc:
            raise ConfigError(f'{spec.source}: sweep.vary."{vk.key}": {exc}') from None


# --- the resolved runs ---------------------------------------------------------

@dataclasses.dataclass
class Plan:
    """The resolved sweep: ``values[key]`` per point, the seeds, the chunks."""

    spec: SweepSpec
    scenario: object
    values: dict  # key -> array (points,) or (points, size)
    seeds: np.ndarray  # the seeds of every point

    @property
    def n_points(self):
        return len(next(iter(self.values.values())))

    @property
    def n_runs(self):
        return self.n_points * len(self.seeds)

    @property
    def n_chunks(self):
        return -(-self.n_runs // self.spec.chunk)

    def chunk_runs(self, c):
        """Run indices ``lo, hi`` of chunk ``c``."""
        lo = c * self.spec.chunk
        return lo, min(lo + self.spec.chunk, self.n_runs)

    def run_overrides(self, lo, hi):
        """``simulate_batch`` overrides and seeds of runs ``lo .. hi - 1``."""
        s = len(self.seeds)
        runs = np.arange(lo, hi)
        pts = runs // s
        over = {k: v[pts] for k, v in self.values.items()}
        return over, self.seeds[runs % s], pts

    def run_table(self, lo=0, hi=None):
        """Columns run, point, seed and the varied values (components split)."""
        hi = self.n_runs if hi is None else hi
        over, seeds, pts = self.run_overrides(lo, hi)
        cols = {"run": np.arange(lo, hi, dtype=np.int64), "point": pts.astype(np.int64),
                "seed": seeds.astype(np.int64)}
        for vk in self.spec.vary:
            v = over[vk.key]
            if vk.kind is tuple:
                for i, name in enumerate(vk.columns):
                    cols[name] = v[:, i]
            else:
                cols[vk.key] = v
        return cols


def _unit_points(spec, dims):
    if spec.sampler == "random":
        return np.random.default_rng(spec.seed).random((spec.points, dims))
    import warnings

    from scipy.stats import qmc
    if spec.sampler == "sobol":
        eng = qmc.Sobol(dims, scramble=True, seed=spec.seed)
    else:
        eng = qmc.LatinHypercube(dims, seed=spec.seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Sobol's "balance properties" note for n != 2^k
        return eng.random(spec.points)


def _from_unit(vk, u):
    if vk.values is not None:
        idx = np.minimum((u[:, 0] * len(vk.values)).astype(np.int64), len(vk.values) - 1)
        return np.array(vk.values)[idx]
    lo, hi = np.array(vk.low), np.array(vk.high)
    if vk.log:
        v = np.exp(np.log(lo) + u * (np.log(hi) - np.log(lo)))
    else:
        v = lo + u * (hi - lo)
    if vk.kind is int:
        return np.rint(v[:, 0]).astype(np.int64)
    return v[:, 0] if vk.kind is float else v


def _levels(vk):
    if vk.values is not None:
        return np.array(vk.values)
    lo, hi = vk.low[0], vk.high[0]
    v = np.geomspace(lo, hi, vk.num) if vk.log else np.linspace(lo, hi, vk.num)
    return np.rint(v).astype(np.int64) if vk.kind is int else v


def plan_sweep(spec):
    """Resolve a spec into its points and seeds (deterministic from the spec)."""
    scenario = spec.base_scenario()
    values = {}
    if spec.sampler == "grid":
        levels = [_levels(vk) for vk in spec.vary]
        idx = np.array(list(itertools.product(*[range(len(lv)) for lv in levels])))
        for j, (vk, lv) in enumerate(zip(spec.vary, levels, strict=True)):
            values[vk.key] = lv[idx[:, j]]
    else:
        width = [1 if vk.values is not None else (vk.size if vk.kind is tuple else 1)
                 for vk in spec.vary]
        u = _unit_points(spec, sum(width))
        j = 0
        for vk, w in zip(spec.vary, width, strict=True):
            values[vk.key] = _from_unit(vk, u[:, j:j + w])
            j += w
    seeds = spec.first_seed + np.arange(spec.seeds, dtype=np.int64)
    if not spec.chunk:  # default: about 64 chunks of 50 to 2000 runs, from the spec alone
        n = len(next(iter(values.values()))) * spec.seeds
        spec = dataclasses.replace(spec, chunk=min(2000, max(50, -(-n // 64))))
    return Plan(spec, scenario, values, seeds)


# --- files in DIR ---------------------------------------------------------------

def _digest(obj):
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def _first_difference(a, b, path=""):
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b), key=str):
            d = _first_difference(a.get(k), b.get(k), f"{path}.{k}" if path else str(k))
            if d:
                return d
        return None
    return None if a == b else (path, a, b)


def _manifest(plan):
    return {"format": _FORMAT, "spec": plan.spec.data, "scenario": plan.scenario.to_dict(),
            "n_points": plan.n_points, "n_runs": plan.n_runs, "chunk": plan.spec.chunk,
            "n_chunks": plan.n_chunks}


def chunk_path(out, c):
    """Where chunk ``c``'s rows are written."""
    return Path(out) / "runs" / f"chunk-{c:06d}.parquet"


def _check_same_sweep(out, manifest):
    from ..io import read_json
    old = read_json(out / "sweep.json")
    old.pop("digest", None)
    for part in ("format", "spec", "scenario", "n_runs", "chunk"):
        d = _first_difference({part: old.get(part)}, {part: manifest[part]})
        if d:
            key, was, now = d
            key = key.split(".", 1)[1] if part in ("spec", "scenario") else key
            what = "the base scenario" if part == "scenario" else "the spec"
            raise BsrtrackError(
                f"{out} holds a different sweep ({what} differs at {key}: {was!r} there, "
                f"{now!r} now); resume it with its own spec or choose another --out")


def _done_chunks(out, plan):
    done = set()
    for c in range(plan.n_chunks):
        p = chunk_path(out, c)
        if p.is_file():
            import pyarrow.parquet as pq
            lo, hi = plan.chunk_runs(c)
            if pq.read_metadata(p).num_rows != hi - lo:
                raise BsrtrackError(f"{p} has {pq.read_metadata(p).num_rows} rows, expected "
                                    f"{hi - lo}: not a chunk of this sweep; remove it and resume")
            done.add(c)
    return done


def _check_out(out, plan, resume):
    """Refuse an ``out`` this sweep cannot use (writes nothing); True if it holds this sweep."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise BsrtrackError(f"--out {out} exists and is not a folder")
    manifest = _manifest(plan)
    if (out / "sweep.json").is_file():
        if not resume:
            raise BsrtrackError(f"{out} already holds a sweep; pass --resume to finish it or "
                                "choose another --out")
        _check_same_sweep(out, manifest)
        return True
    if resume:
        raise BsrtrackError(f"--resume: {out} holds no sweep to resume (no sweep.json)")
    return False


def _create(out, plan):
    """Write the sweep's record (spec, base scenario, runs) into a new ``out``."""
    from ..io import atomic_write_json, atomic_write_parquet, atomic_write_text
    manifest = _manifest(plan)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    import pyarrow as pa
    atomic_write_parquet(out / "plan.parquet", pa.table(plan.run_table()))
    src = Path(plan.spec.source)
    if src.suffix == ".toml" and src.is_file():  # the spec as written, for the record
        atomic_write_text(out / "spec.toml", src.read_text(encoding="utf-8"))
    atomic_write_json(out / "sweep.json", {**manifest, "digest": _digest(manifest)})


# --- running --------------------------------------------------------------------

def _chunk_task(scenario, overrides, seeds, threads):
    """One chunk on a worker: its metric columns (see `rows_from_batch`)."""
    from ..batch import simulate_batch
    from .cluster import run_locked
    batch = run_locked(simulate_batch, scenario, seeds, overrides, threads=threads)
    return rows_from_batch(batch)


def rows_from_batch(batch):
    """Metric columns of a `BatchResult`: every metric, ``success`` and ``status``."""
    cols = {k: np.asarray(v) for k, v in batch.metrics.items()}
    cols["success"] = np.asarray(batch.success)
    status = getattr(batch, "status", None)
    if status is not None:
        cols["status"] = np.asarray(status).astype(str)
    return cols


def _write_chunk(out, plan, c, metrics):
    import pyarrow as pa

    from ..io import atomic_write_parquet
    lo, hi = plan.chunk_runs(c)
    atomic_write_parquet(chunk_path(out, c), pa.table({**plan.run_table(lo, hi), **metrics}))


def run_sweep(spec, out, *, scheduler=None, workers=None, client=None, resume=False, threads=1,
              progress=True, report=True, dashboard=":8787"):
    """Run (or resume) a sweep on Dask; returns the output folder.

    Parameters
    ----------
    spec : SweepSpec, str or Path
        The spec (or a path to its TOML).
    out : str or Path
        Output folder: ``sweep.json``, ``plan.parquet``, ``runs/*.parquet``,
        and (``report``) ``summary.md`` with figures.
    scheduler : str, optional
        A running Dask scheduler (``tcp://host:8786``); default: a
        `LocalCluster` of ``workers`` single-threaded processes.
    client : distributed.Client, optional
        An open client to use instead (left open).
    resume : bool
        Continue the sweep already in ``out`` (only its missing chunks run).
    threads : int
        Numba threads per chunk.
    progress : bool
        Show a progress bar of chunks and runs (stderr).
    """
    if not isinstance(spec, SweepSpec):
        spec = load_sweep_spec(spec)
    plan = plan_sweep(spec)
    out = Path(out)
    with writer_lock(out):  # one writer at a time (resumable folders are written in place)
        existing = _check_out(out, plan, resume)
        done = _done_chunks(out, plan) if existing else set()
        todo = [c for c in range(plan.n_chunks) if c not in done]
        runs_done = sum(np.subtract(*plan.chunk_runs(c)[::-1]) for c in done)
        print(f"sweep: {plan.n_points} points x {len(plan.seeds)} seeds = {plan.n_runs} runs in "
              f"{plan.n_chunks} chunks" + (f"; {len(done)} already done" if done else ""),
              file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        if todo:
            _execute(out, plan, todo, runs_done, (scheduler, workers, dashboard, client), threads,
                     progress, existing)
        elapsed = time.perf_counter() - t0
        print(f"sweep: {plan.n_runs} runs in {out / 'runs'} ({elapsed:.1f} s in this invocation)",
              file=sys.stderr, flush=True)
        if report:
            from .sweep_report import sweep_report
            sweep_report(out)
    return out


def _execute(out, plan, todo, runs_done, where, threads, progress, existing):
    from distributed import KilledWorker, as_completed

    from .._progress import bar as progress_bar
    from .cluster import open_client, total_threads
    tag = _digest(_manifest(plan))[:10]
    scheduler, workers, dashboard, client = where
    with open_client(scheduler, workers, dashboard, quiet=client is not None,
                     client=client, threads=threads) as client:
        # Only now, with a cluster to run on, does the folder change.
        if existing:
            for tmp in (out / "runs").glob(".chunk-*.tmp"):  # left by a killed client
                tmp.unlink(missing_ok=True)
        else:
            _create(out, plan)
        pending = iter(todo)
        futures = {}
        ac = as_completed()

        def submit():
            # Keep about 3 chunks per worker thread in flight (workers may join later):
            # enough to keep every core busy, without holding a huge sweep in memory.
            limit = max(4, 3 * total_threads(client))
            while len(futures) < limit:
                c = next(pending, None)
                if c is None:
                    return
                over, seeds, _ = plan.run_overrides(*plan.chunk_runs(c))
                fut = client.submit(_chunk_task, plan.scenario, over, seeds, threads,
                                    key=f"bsrtrack-sweep-{tag}-{c}", priority=-c)
                futures[fut.key] = c
                ac.add(fut)

        submit()
        n_chunks = plan.n_chunks
        chunks_done = n_chunks - len(todo)
        bar = progress_bar(total=plan.n_runs, initial=runs_done, unit="run", quiet=not progress,
                           desc=f"chunks {chunks_done}/{n_chunks}")
        try:
            for fut in ac:
                c = futures.pop(fut.key)
                try:
                    metrics = fut.result()
                except KilledWorker:
                    raise BsrtrackError(
                        f"chunk {c} (runs {plan.chunk_runs(c)}) killed every worker that ran it; "
                        f"the other chunks are kept: find the cause (memory?) and --resume"
                    ) from None
                _write_chunk(out, plan, c, metrics)
                fut.release()
                chunks_done += 1
                lo, hi = plan.chunk_runs(c)
                bar.set_description(f"chunks {chunks_done}/{n_chunks}")
                bar.update(hi - lo)
                submit()
        finally:
            bar.close()
