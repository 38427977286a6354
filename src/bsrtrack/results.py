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

`load_results` reads any of these folders back.
"""

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import BsrtrackError
from .io import atomic_write_json, atomic_write_text, provenance

__all__ = ["load_results", "ExperimentResults", "write_run", "write_trace", "TRACE_FILE"]

TRACE_FILE = "trace.parquet"
_ROW_GROUP = 1 << 20  # rows per Parquet row group (and per progress step)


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
            callback(progress and n > _ROW_GROUP, n, f"writing {Path(path).name}",
                     unit="row") as report:
        for lo in range(0, max(n, 1), _ROW_GROUP):
            chunk = trace[lo:lo + _ROW_GROUP]
            writer.write_table(pa.Table.from_arrays(
                [pa.array(np.ascontiguousarray(chunk[:, j])) for j in range(trace.shape[1])],
                schema=schema))
            if report:
                report(min(lo + _ROW_GROUP, n), n)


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


def write_run(folder, res, *, seed, figures=True, fmt="png", dpi=None, csv=False,
              unwrap_heading=False, write_provenance=True):
    """Write one run's folder (see the module docstring); returns its summary dict.

    ``res.scenario`` must already carry ``seed`` as ``simulation.seed``.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write_text(folder / "scenario.toml", res.scenario.to_toml())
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
    """A `reproduce` or `compare` folder read back.

    Attributes
    ----------
    kind : str
        "reproduce", "compare" or "adrc-plus".
    path : pathlib.Path
    summary : dict
        summary.json (reproduce), adrc_plus.json (adrc-plus) or {} (compare).
    provenance : dict
        provenance.json ({} for folders of earlier versions).
    runs : dict of str -> SimulationResult
        Reproduce: every preset's run, by scenario name.
    table : list of dict
        Compare: one row per controller, trajectory and condition (compare.csv).
    """

    kind: str
    path: Path
    summary: dict = field(default_factory=dict)
    provenance: dict = field(default_factory=dict)
    runs: dict = field(default_factory=dict)
    table: list = field(default_factory=list)

    @property
    def status(self):
        """The folder's status (provenance), e.g. "completed"."""
        return self.provenance.get("status")

    def to_pandas(self):
        """Compare: the table as a DataFrame; reproduce: one row of metrics per run."""
        import pandas as pd
        if self.kind == "compare":
            return pd.DataFrame(self.table)
        return pd.DataFrame({n: r.metrics for n, r in self.runs.items()}).T


def _read_json(path):
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise BsrtrackError(f"cannot read {path}: {exc}") from None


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


def _load_compare(folder):
    import csv
    with (folder / "compare.csv").open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    text_cols = {"controller", "scenario", "condition"}
    table = [{k: (v if k in text_cols else float(v)) for k, v in row.items()} for row in rows]
    return table


def load_results(path):
    """Read back a folder written by `bsrtrack run`, `reproduce`, `compare` or `adrc-plus`.

    Parameters
    ----------
    path : path
        The folder (or its ``latest`` link, e.g. ``bsrtrack-results/reproduce/latest``).

    Returns
    -------
    SimulationResult or ExperimentResults
        A run folder (also each preset folder inside a reproduce folder)
        gives a `SimulationResult` with its scenario, trace (named
        signals), metrics, ``status``, ``message`` and ``seed``; the other
        folders give an `ExperimentResults`.
    """
    folder = Path(path)
    if not folder.is_dir():
        raise BsrtrackError(f"{folder} is not a results folder (no such folder)")
    prov = _read_json(folder / "provenance.json") if (folder / "provenance.json").is_file() \
        else {}
    if (folder / TRACE_FILE).is_file() and (folder / "scenario.toml").is_file():
        return _load_run(folder)
    if (folder / "compare.csv").is_file():
        return ExperimentResults("compare", folder, {}, prov, {}, _load_compare(folder))
    if (folder / "adrc_plus.json").is_file():
        return ExperimentResults("adrc-plus", folder, _read_json(folder / "adrc_plus.json"), prov)
    if (folder / "REPORT.md").is_file() and (folder / "summary.json").is_file():
        runs = {sub.name: _load_run(sub) for sub in sorted(folder.iterdir())
                if (sub / TRACE_FILE).is_file()}
        return ExperimentResults("reproduce", folder, _read_json(folder / "summary.json"), prov,
                                 runs)
    raise BsrtrackError(f"{folder} holds no bsrtrack results (no {TRACE_FILE}, compare.csv, "
                        "adrc_plus.json or REPORT.md)")
