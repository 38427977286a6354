"""Results folders: what `bsrtrack run`, `reproduce` and `compare` write, and reading them back.

A run folder holds

- ``scenario.toml``: the fully resolved scenario, with the seed actually
  used as ``simulation.seed``; ``bsrtrack run FOLDER/scenario.toml``
  reproduces the run bit for bit;
- ``trace.parquet``: every recorded signal as a float64 column named as in
  `SimulationResult.names` (Apache Parquet: typed, exact, compressed, and
  read directly by pandas, polars, DuckDB, R's arrow and MATLAB's
  ``parquetread``); ``trace.csv`` beside it on request (``--csv``);
- ``summary.json``: metrics, status, message and seed;
- ``provenance.json``: bsrtrack, Python, numpy and numba versions, the
  command line, seed and status;
- the figures.

`load_results` reads any of these folders back, and those of every other
command (docs/results-files.md).
"""

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import BsrtrackError
from .io import atomic_write_json, atomic_write_text, provenance, read_json

__all__ = ["load_results", "ExperimentResults", "write_run", "write_trace", "TRACE_FILE",
           "TRACE_ROW_GROUP"]

TRACE_FILE = "trace.parquet"
#: Rows per Parquet row group and per progress step.  Each group's columns are
#: copied out of the row-major trace (8 bytes x 52 columns a row): 65,536 rows
#: keep the copy at 27 MB, where a group of 2^20 rows doubled a run's peak memory.
TRACE_ROW_GROUP = 1 << 16
_BAR_ROWS = 1 << 20  # a bar only for traces longer than this


def write_trace(path, res, progress=True):
    """Write ``res.trace`` as Parquet, one float64 column per signal."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ._progress import callback
    trace = np.asarray(res.trace, dtype=np.float64)
    schema = pa.schema([pa.field(n, pa.float64()) for n in res.names],
                       metadata={"bsrtrack.scenario": res.scenario.name,
                                 "bsrtrack.units": "SI: s, m, rad, m/s, rad/s, N, N m"})
    n = len(trace)
    with pq.ParquetWriter(path, schema, compression="zstd") as writer, \
            callback(progress and n > _BAR_ROWS, n, f"writing {Path(path).name}",
                     unit="row") as report:
        for lo in range(0, max(n, 1), TRACE_ROW_GROUP):
            chunk = trace[lo:lo + TRACE_ROW_GROUP]
            writer.write_table(pa.Table.from_arrays(
                [pa.array(np.ascontiguousarray(chunk[:, j])) for j in range(trace.shape[1])],
                schema=schema))
            if report:
                report(min(lo + TRACE_ROW_GROUP, n), n)


def _write_csv(path, res):
    import io
    buf = io.StringIO()
    np.savetxt(buf, res.trace, delimiter=",", header=",".join(res.names), comments="",
               fmt="%.17g")  # 17 digits: reads back to the same doubles
    atomic_write_text(path, buf.getvalue())


def run_summary(res, seed):
    """The summary.json of one run."""
    return {"name": res.scenario.name, "status": res.status, "message": res.message,
            "success": bool(res.success), "seed": int(seed),
            "scenarios": {res.scenario.name: res.summary()}, "metrics": res.metrics}


#: Where a run folder keeps the CSV a trajectory was read from.
TRAJECTORY_CSV = "trajectory.csv"


def _scenario_toml(scenario, folder):
    """The resolved scenario.toml of a run folder.

    A CSV trajectory's file is copied into the folder (``trajectory.csv``) and
    scenario.toml names the copy, relative to itself: the folder re-runs as it
    ran after the original file moves or changes.
    """
    src = getattr(scenario.trajectory, "path", None)
    if src is None:
        return scenario.to_toml()
    import shutil

    from ._toml import dumps
    dest = folder / TRAJECTORY_CSV
    if Path(src).resolve() != dest.resolve():
        tmp = dest.with_name(f".{dest.name}.tmp")
        shutil.copyfile(src, tmp)
        tmp.replace(dest)
    data = scenario.to_dict()
    data["trajectory"]["path"] = TRAJECTORY_CSV
    return dumps(data)


def write_run(folder, res, *, seed, figures=True, fmt="png", dpi=None, csv=False,
              unwrap_heading=False, write_provenance=True):
    """Write one run's folder (see the module docstring); returns its summary dict.

    ``res.scenario`` must already carry ``seed`` as ``simulation.seed``.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write_text(folder / "scenario.toml", _scenario_toml(res.scenario, folder))
    write_trace(folder / TRACE_FILE, res)
    if csv:
        _write_csv(folder / "trace.csv", res)
    summary = run_summary(res, seed)
    atomic_write_json(folder / "summary.json", summary)
    if figures:
        from .plots import save_figures
        save_figures(res, folder, fmt=fmt, dpi=dpi, unwrap_heading=unwrap_heading)
    if write_provenance:
        atomic_write_json(folder / "provenance.json",
                          provenance("run", summary["status"], seeds=[int(seed)],
                                     scenario=res.scenario.name))
    return summary


@dataclass
class ExperimentResults:
    """A results folder of a command other than `bsrtrack run`, read back.

    Attributes
    ----------
    kind : str
        The command: "reproduce", "compare", "adrc-plus", "protocol" (a folder of earlier versions),
        "nmpc-ablation", "sweep", "tune", "log-report" or "analyze".
    path : pathlib.Path
    summary : dict
        The folder's summary document: summary.json (reproduce, log-report),
        comparison.json (compare), adrc_plus.json, protocol.json (earlier versions), nmpc_ablation.json, sweep.json (sweep),
        tune.json and result.json (tune: ``{"spec": ..., "result": ...}``),
        analysis.json; {} for a compare folder of earlier versions.  Non-finite values restored
        (`bsrtrack.io.json_loads`).
    provenance : dict
        provenance.json ({} where the command writes none: sweep, tune,
        log-report, and folders of earlier versions).
    runs : dict of str -> SimulationResult
        Reproduce: every preset's run, by scenario name.
    table : list of dict
        Compare: one row per cell (controller, path, set, condition and the
        cell's distribution: ``n``, ``median``, ``p95``, ``p99``, ``max`` [m],
        ``lost``, ``diverged``, whole-run figures); of earlier versions, one row
        per controller, trajectory and condition (compare.csv; counts as int).
        Protocol (earlier versions): one row per cell.  Tune: one row per completed
        trial (trials.csv).  Sweep: none (see ``runs_table``).
    runs_table : pyarrow.Table or None
        One row per run: compare's runs.parquet (controller, path, set,
        condition, draw, seed, status, failed_solves and the metrics), that of
        earlier protocol folders, a sweep's
        plan joined with every chunk written so far (a partial sweep has fewer
        rows than ``summary["n_runs"]``).
    """

    kind: str
    path: Path
    summary: dict = field(default_factory=dict)
    provenance: dict = field(default_factory=dict)
    runs: dict = field(default_factory=dict)
    table: list = field(default_factory=list)
    runs_table: object = None

    @property
    def status(self):
        """The folder's status: provenance's (e.g. "completed"); a sweep is "completed" or
        "partial" (chunks missing); None where the folder records none."""
        if self.kind == "sweep" and self.runs_table is not None:
            done = self.runs_table.num_rows == self.summary.get("n_runs")
            return "completed" if done else "partial"
        return self.provenance.get("status")

    def to_pandas(self):
        """The runs table as a DataFrame where there is one (compare, protocol, sweep),
        else the table (tune), else one row of metrics per run (reproduce)."""
        import pandas as pd
        if self.runs_table is not None:
            return self.runs_table.to_pandas()
        if self.table:
            return pd.DataFrame(self.table)
        return pd.DataFrame({n: r.metrics for n, r in self.runs.items()}).T


_read_json = read_json


def _load_run(folder):
    import pyarrow.parquet as pq

    from .kernels.loop import TRACE_NAMES
    from .scenario import load_scenario
    from .simulation import SimulationResult
    summary = _read_json(folder / "summary.json")
    scenario = load_scenario(folder / "scenario.toml")
    table = pq.read_table(folder / TRACE_FILE)
    n = table.num_rows
    trace = np.full((n, len(TRACE_NAMES)), np.nan)
    for j, name in enumerate(TRACE_NAMES):
        if name in table.column_names:
            trace[:, j] = table.column(name).to_numpy()
    metrics = {k: (None if isinstance(v, float) and math.isnan(v) else v)
               for k, v in summary["metrics"].items()}
    res = SimulationResult(scenario, trace, metrics, summary["status"], summary["message"])
    res.seed = summary.get("seed")
    return res


_INT = re.compile(r"-?[0-9]+")


def _csv_rows(path, text_cols):
    """A CSV's rows: ``text_cols`` as text, integers (no point, no exponent) as int, the
    rest as float (``nan`` included)."""
    import csv
    with path.open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    return [{k: (v if k in text_cols else int(v) if _INT.fullmatch(v) else float(v))
             for k, v in row.items()} for row in rows]


def _read_parquet(path):
    import pyarrow.parquet as pq
    try:
        return pq.read_table(path)
    except (OSError, ValueError) as exc:
        raise BsrtrackError(f"cannot read {path}: {exc}") from None


def _load_compare(folder, prov):
    runs = folder / "runs.parquet"
    return ExperimentResults("compare", folder, {}, prov,
                             table=_csv_rows(folder / "compare.csv",
                                             {"controller", "scenario", "condition"}),
                             runs_table=_read_parquet(runs) if runs.is_file() else None)


def _load_comparison(folder, prov):
    """A ``bsrtrack compare`` folder: comparison.json, one row per cell, runs.parquet."""
    summary = _read_json(folder / "comparison.json")
    sets = {p: s for s, key in (("design", "design"), ("held-out", "held_out"),
                                ("missions", "missions")) for p in summary.get(key, [])}
    table = [{"controller": c, "path": p, "set": sets.get(p), "condition": k, **dist}
             for (c, p, k), dist in ((key.split("|"), v) for key, v in summary["cells"].items())]
    return ExperimentResults("compare", folder, summary, prov, table=table,
                             runs_table=_read_parquet(folder / "runs.parquet"))


def _load_protocol(folder, prov):
    summary = _read_json(folder / "protocol.json")
    table = [{"controller": c, "path": p, "condition": k, **dist}
             for (c, p, k), dist in ((key.split("|"), v) for key, v in summary["cells"].items())]
    runs = folder / "runs.parquet"
    return ExperimentResults("protocol", folder, summary, prov, table=table,
                             runs_table=_read_parquet(runs) if runs.is_file() else None)


def _load_sweep(folder):
    import pyarrow as pa
    summary = _read_json(folder / "sweep.json")
    chunks = sorted((folder / "runs").glob("chunk-*.parquet"))
    if chunks:
        runs = pa.concat_tables([_read_parquet(c) for c in chunks], promote_options="default")
    else:
        runs = _read_parquet(folder / "plan.parquet").slice(0, 0)
    return ExperimentResults("sweep", folder, summary, {}, runs_table=runs)


def _load_tune(folder):
    spec = _read_json(folder / "tune.json")
    result = _read_json(folder / "result.json") if (folder / "result.json").is_file() else None
    trials = folder / "trials.csv"
    table = _csv_rows(trials, set()) if trials.is_file() else []
    return ExperimentResults("tune", folder, {"spec": spec, "result": result}, {}, table=table)


#: File that identifies each kind of folder, in the order they are tried.
_SINGLE = (("adrc_plus.json", "adrc-plus"), ("nmpc_ablation.json", "nmpc-ablation"),
           ("analysis.json", "analyze"))


def load_results(path):
    """Read back any folder bsrtrack writes.

    Parameters
    ----------
    path : path
        The folder (or its ``latest`` link, e.g. ``bsrtrack-results/reproduce/latest``)
        of ``bsrtrack run``, ``reproduce``, ``compare``, ``protocol`` (also
        ``--nmpc-ablation``), ``sweep``, ``tune``, ``log-report``, ``adrc-plus`` or
        ``analyze``.

    Returns
    -------
    SimulationResult or ExperimentResults
        A run folder (also each preset folder inside a reproduce folder)
        gives a `SimulationResult` with its scenario, trace (named
        signals), metrics, ``status``, ``message`` and ``seed``; the other
        folders give an `ExperimentResults` (its ``kind`` names the command).

    Raises
    ------
    BsrtrackError
        One line: not a folder, no bsrtrack results in it, or a file in it that
        cannot be read.
    """
    folder = Path(path)
    if not folder.is_dir():
        raise BsrtrackError(f"{folder} is not a results folder (no such folder)")
    prov = _read_json(folder / "provenance.json") if (folder / "provenance.json").is_file() \
        else {}
    if (folder / TRACE_FILE).is_file() and (folder / "scenario.toml").is_file():
        return _load_run(folder)
    if (folder / "comparison.json").is_file():
        return _load_comparison(folder, prov)
    if (folder / "compare.csv").is_file():
        return _load_compare(folder, prov)
    if (folder / "protocol.json").is_file():
        return _load_protocol(folder, prov)
    if (folder / "sweep.json").is_file():
        return _load_sweep(folder)
    if (folder / "tune.json").is_file():
        return _load_tune(folder)
    for name, kind in _SINGLE:
        if (folder / name).is_file():
            return ExperimentResults(kind, folder, _read_json(folder / name), prov)
    if (folder / "REPORT.md").is_file() and (folder / "summary.json").is_file():
        summary = _read_json(folder / "summary.json")
        if prov.get("kind", "reproduce") != "reproduce" or "log" in summary:
            return ExperimentResults("log-report", folder, summary, prov)
        runs = {sub.name: _load_run(sub) for sub in sorted(folder.iterdir())
                if (sub / TRACE_FILE).is_file()}
        return ExperimentResults("reproduce", folder, summary, prov, runs)
    raise BsrtrackError(f"{folder} holds no bsrtrack results (none of {TRACE_FILE}, "
                        "comparison.json, compare.csv, protocol.json, sweep.json, tune.json, adrc_plus.json, "
                        "nmpc_ablation.json, analysis.json, REPORT.md)")
