"""Robustness maps of a sweep: ``bsrtrack sweep-report DIR``.

Reads ``DIR/runs`` (every chunk) and writes ``DIR/summary.md`` and figures in
``DIR/figures/``: for each pair of varied columns (the first ``max_pairs``),
a heat map of the median of the metric and one of the fraction of runs lost,
and for every varied column a marginal plot (median, p95 and fraction lost
against its value).  A varied column with at most 12 distinct values is
shown level by level; one with more is cut into 8 bins of equal width.
A run is lost when its status is not ``tracking`` (runs without a status:
when it diverged or did not converge).
"""

from pathlib import Path

import numpy as np

from ..errors import BsrtrackError
from ..io import atomic_savefig, atomic_write_text, read_json
from ..status import RunStatus

__all__ = ["sweep_report", "load_runs", "lost_mask"]

_FIXED = {"run", "point", "seed"}
_LEVELS = 12
_BINS = 8


def load_runs(out):
    """Every run of the sweep in ``out`` as a DataFrame sorted by run (needs pandas)."""
    import pandas as pd
    runs = Path(out) / "runs"
    if not runs.is_dir() or not any(runs.glob("chunk-*.parquet")):
        raise BsrtrackError(f"{out} holds no sweep results (no {runs}/chunk-*.parquet)")
    df = pd.read_parquet(runs)
    return df.sort_values("run", kind="stable").reset_index(drop=True)


def lost_mask(df):
    """True for runs that are not tracking the path."""
    if "status" in df:
        return (df["status"] != RunStatus.TRACKING).to_numpy()
    return ~(df["success"].to_numpy(bool) & df["converged"].to_numpy(bool))


def _varied(df, out):
    meta = read_json(Path(out) / "sweep.json")
    keys = list(meta["spec"]["sweep"]["vary"])
    cols = [c for c in df.columns if c in keys or c.split("[")[0] in keys]
    return [c for c in cols if df[c].nunique() > 1], meta


def _binned(values):
    """Labels (sorted) and the label index of each run."""
    uniq = np.unique(values)
    if len(uniq) <= _LEVELS:
        return [f"{u:.4g}" for u in uniq], np.searchsorted(uniq, values), uniq
    edges = np.linspace(values.min(), values.max(), _BINS + 1)
    idx = np.clip(np.searchsorted(edges, values, side="right") - 1, 0, _BINS - 1)
    centres = 0.5 * (edges[:-1] + edges[1:])
    return [f"{c:.4g}" for c in centres], idx, centres


def _stats(v):
    v = v[np.isfinite(v)]
    if not v.size:
        return dict(median=np.nan, p95=np.nan, p99=np.nan, max=np.nan)
    return dict(median=np.median(v), p95=np.quantile(v, 0.95), p99=np.quantile(v, 0.99),
                max=v.max())


def _plt():
    from ..plots import _plt as plt
    return plt()


def _safe(name):
    return name.replace("[", "_").replace("]", "").replace(".", "-")


def _heatmap(grid, xl, yl, title, cbar, path, cmap):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    fig.subplots_adjust(left=0.16, right=0.95, top=0.9, bottom=0.14)
    finite = grid[np.isfinite(grid)]
    norm = None
    if finite.size and finite.min() > 0 and finite.max() > 20 * finite.min():
        from matplotlib.colors import LogNorm  # errors spanning decades
        norm = LogNorm(finite.min(), finite.max())
    im = ax.imshow(grid, origin="lower", aspect="auto", cmap=cmap, norm=norm)
    ax.set_xticks(range(len(xl[1])), xl[1], rotation=45, fontsize=8)
    ax.set_yticks(range(len(yl[1])), yl[1], fontsize=8)
    ax.set_xlabel(xl[0])
    ax.set_ylabel(yl[0])
    ax.set_title(title, fontsize=10)
    fig.colorbar(im, ax=ax, label=cbar)
    if grid.size <= 144:
        for (i, j), v in np.ndenumerate(grid):
            if np.isfinite(v):
                r, g, b, _ = im.cmap(im.norm(v))
                ink = "k" if 0.299 * r + 0.587 * g + 0.114 * b > 0.5 else "w"
                ax.text(j, i, f"{v:.3g}", ha="center", va="center", fontsize=7, color=ink)
    atomic_savefig(fig, path, dpi=90)
    plt.close(fig)


def sweep_report(out, metric=None, max_pairs=3, figures=True):
    """Write ``summary.md`` and the figures of the sweep in ``out``; returns its path."""
    out = Path(out)
    df = load_runs(out)
    cols, meta = _varied(df, out)
    metric = metric or meta["spec"]["sweep"].get("metric", "ed_ss")
    if metric not in df:
        numeric = [c for c in df.columns if c not in _FIXED and df[c].dtype.kind == "f"]
        raise BsrtrackError(f"unknown metric {metric!r}; metrics: {', '.join(numeric)}")
    lost = lost_mask(df)
    m = df[metric].to_numpy(float)
    n_exp = meta["n_runs"]
    lines = [f"# Sweep summary: {meta['scenario'].get('name', '')}", "",
             f"{len(df)} of {n_exp} runs ({meta['n_points']} points x "
             f"{n_exp // meta['n_points']} seeds); sampler "
             f"{meta['spec']['sweep'].get('sampler', 'grid')}; varied: "
             f"{', '.join(cols) or 'nothing'}.", ""]
    if "status" in df:
        counts = df["status"].value_counts()
        lines += ["| status | runs |", "|---|---|"]
        lines += [f"| {k} | {v} |" for k, v in counts.items()] + [""]
    s = _stats(m)
    lines += [f"`{metric}` over all runs: median {s['median']:.4g}, p95 {s['p95']:.4g}, "
              f"p99 {s['p99']:.4g}, max {s['max']:.4g}; fraction lost {lost.mean():.3f}.", ""]
    fig_dir = out / "figures"
    for c in cols:
        labels, idx, centres = _binned(df[c].to_numpy(float))
        lines += [f"## {c}", "", f"| {c} | runs | median {metric} | p95 | p99 | max | lost |",
                  "|---|---|---|---|---|---|---|"]
        med, p95, frac = [], [], []
        for j, lab in enumerate(labels):
            sel = idx == j
            st = _stats(m[sel])
            med.append(st["median"])
            p95.append(st["p95"])
            frac.append(lost[sel].mean() if sel.any() else np.nan)
            lines.append(f"| {lab} | {int(sel.sum())} | {st['median']:.4g} | {st['p95']:.4g} | "
                         f"{st['p99']:.4g} | {st['max']:.4g} | {frac[-1]:.3f} |")
        lines.append("")
        if figures:
            plt = _plt()
            fig, ax = plt.subplots(figsize=(6.0, 4.0))
            fig.subplots_adjust(left=0.13, right=0.87, top=0.92, bottom=0.13)
            ax.plot(centres, med, "o-", label=f"median {metric}")
            ax.plot(centres, p95, "s--", label="p95")
            ax.set_xlabel(c)
            ax.set_ylabel(metric)
            ax2 = ax.twinx()
            ax2.plot(centres, frac, "^:", color="C3", label="fraction lost")
            ax2.set_ylabel("fraction lost")
            ax2.set_ylim(-0.02, 1.02)
            ax.legend(loc="upper left", fontsize=8)
            ax2.legend(loc="upper right", fontsize=8)
            name = f"marginal-{_safe(c)}.png"
            atomic_savefig(fig, fig_dir / name, dpi=90)
            plt.close(fig)
            lines += [f"![{c}](figures/{name})", ""]
    pairs = [(a, b) for i, a in enumerate(cols) for b in cols[i + 1:]][:max_pairs]
    for xc, yc in pairs:
        xl, xi, _ = _binned(df[xc].to_numpy(float))
        yl, yi, _ = _binned(df[yc].to_numpy(float))
        g_m = np.full((len(yl), len(xl)), np.nan)
        g_l = np.full((len(yl), len(xl)), np.nan)
        for i in range(len(yl)):
            for j in range(len(xl)):
                sel = (yi == i) & (xi == j)
                if sel.any():
                    g_m[i, j] = _stats(m[sel])["median"]
                    g_l[i, j] = lost[sel].mean()
        lines += [f"## {yc} against {xc}", ""]
        if figures:
            a = f"heatmap-{_safe(metric)}-{_safe(xc)}-{_safe(yc)}.png"
            b = f"heatmap-lost-{_safe(xc)}-{_safe(yc)}.png"
            _heatmap(g_m, (xc, xl), (yc, yl), f"median {metric}", metric, fig_dir / a, "viridis")
            _heatmap(g_l, (xc, xl), (yc, yl), "fraction of runs lost", "fraction lost",
                     fig_dir / b, "magma")
            lines += [f"![median {metric}](figures/{a})", f"![fraction lost](figures/{b})", ""]
    path = out / "summary.md"
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path
