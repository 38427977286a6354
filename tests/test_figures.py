"""Figures fit for a paper: nothing clipped, distinct styles, wrapped heading, labelled axes,
vector formats; a diverged run still gets its summary and figures."""

import json
import math
import xml.etree.ElementTree as ET

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")

import bsrtrack  # noqa: E402
from bsrtrack import plots  # noqa: E402
from bsrtrack.cli import main  # noqa: E402


@pytest.fixture(scope="module")
def circle():
    return bsrtrack.simulate(bsrtrack.load_scenario("paper-circle"))


@pytest.mark.parametrize("stem", list(plots.FIGURES))
def test_no_label_is_clipped(circle, stem):
    """Everything drawn (labels, tick labels, titles, legends) lies inside the figure."""
    axes = plots.FIGURES[stem](circle)
    fig = np.atleast_1d(axes)[0].figure
    fig.canvas.draw()
    drawn = fig.get_tightbbox(fig.canvas.get_renderer())  # [inch]
    page = fig.bbox_inches
    tol = 1e-3
    assert drawn.x0 >= page.x0 - tol and drawn.y0 >= page.y0 - tol, (stem, drawn, page)
    assert drawn.x1 <= page.x1 + tol and drawn.y1 <= page.y1 + tol, (stem, drawn, page)
    for ax in fig.axes:
        assert ax.get_xlabel() or ax.get_shared_x_axes().get_siblings(ax) != [ax], stem
        assert ax.get_ylabel().endswith("]"), (stem, ax.get_ylabel())  # a unit
    matplotlib.pyplot.close(fig)


def test_propellers_have_distinct_colours_and_line_styles(circle):
    ax = plots.plot_forces(circle)
    lines = [ln for ln in ax.get_lines() if ln.get_label().startswith("f")]
    assert len(lines) == 4
    assert len({ln.get_color() for ln in lines}) == 4
    assert len({str(ln.get_dashes() if hasattr(ln, "get_dashes") else ln.get_linestyle())
                for ln in lines} | {ln.get_linestyle() for ln in lines}) >= 4
    styles = [plots.line_style(i) for i in range(5)]  # five controllers of `compare`
    assert len({s["color"] for s in styles}) == 5 and len({str(s["ls"]) for s in styles}) == 5
    matplotlib.pyplot.close(ax.figure)


def _luminance(hex_colour):
    r, g, b = (int(hex_colour[i:i + 2], 16) / 255 for i in (1, 3, 5))
    return 0.2126 * r + 0.7152 * g + 0.0722 * b


def test_series_colours_stay_apart_in_grey_or_by_style():
    """Two series either differ in luminance (grey print, colour blindness) or in dash."""
    styles = [plots.line_style(i) for i in range(5)]
    for i in range(5):
        for j in range(i + 1, 5):
            assert styles[i]["ls"] != styles[j]["ls"] or abs(
                _luminance(styles[i]["color"]) - _luminance(styles[j]["color"])) > 0.1


def test_heading_wrapped_to_minus_pi_pi_unless_asked(circle):
    assert np.abs(circle["psi"]).max() > 2 * math.pi  # the plant's psi is continuous
    axs = plots.plot_yaw(circle)
    ys = np.concatenate([ln.get_ydata() for ln in axs[0].get_lines()])
    ys = ys[np.isfinite(ys)]
    assert ys.min() > -math.pi and ys.max() <= math.pi
    assert axs[1].get_ylabel() == "e_theta [rad]"
    matplotlib.pyplot.close(axs[0].figure)
    axs = plots.plot_yaw(circle, unwrap_heading=True)
    assert np.nanmax(axs[0].get_lines()[0].get_ydata()) > 2 * math.pi
    matplotlib.pyplot.close(axs[0].figure)


def test_wrap_pi_is_half_open_at_minus_pi():
    a = np.array([-math.pi, math.pi, 3 * math.pi, 0.5, -7.0])
    w = plots.wrap_pi(a)
    assert w[0] == pytest.approx(math.pi) and w[1] == pytest.approx(math.pi)
    assert w[2] == pytest.approx(math.pi) and w[3] == 0.5
    assert w[4] == pytest.approx(-7.0 + 2 * math.pi)


def test_diverged_run_with_vector_figures_exits_1_and_writes_everything(tmp_path, capsys):
    out = tmp_path / "div"
    code = main(["run", "paper-circle", "--set", "thrusters.f_min=-1e9", "--set",
                 "thrusters.f_max=1e9", "--set", "controller.yaw.b0=-16.55", "--set",
                 "simulation.duration=30", "--out", str(out), "--format", "svg"])
    assert code == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "diverged" and summary["message"].startswith("diverged at t")
    for stem in plots.FIGURES:
        root = ET.parse(out / f"{stem}.svg").getroot()  # a valid SVG document
        assert root.tag.endswith("svg")
    import re
    assert re.search(r"^  status +diverged$", capsys.readouterr().out, re.M)


def test_pdf_figures(tmp_path, circle):
    paths = plots.save_figures(circle, tmp_path, fmt="pdf", dpi=300)
    for p in paths:
        data = open(p, "rb").read()
        assert data.startswith(b"%PDF-") and data.rstrip().endswith(b"%%EOF")


def test_compare_folder_plots_are_labelled_and_load_back(tmp_path):
    from bsrtrack.experiments.comparison import load_spec, run_comparison
    cfg_path = tmp_path / "cmp.toml"
    cfg_path.write_text(
        '[comparison]\nbase = "paper-straight-los"\ndraws = 2\nduration = 12.0\n'
        'window = 4.0\ndecimate = 5\n'
        '[controllers.adrc-plus]\ntype = "adrc-plus"\n[controllers.pid]\ntype = "pid"\n'
        '[paths.circle]\nset = "design"\nkind = "circle"\nradius = 1.0\nomega = 0.1\n'
        'initial = [1.0, 0.0, 1.5707963]\n'
        '[conditions.nominal]\n')
    out = tmp_path / "cmp"
    summary = run_comparison(load_spec(cfg_path), out, progress=None)
    loaded = bsrtrack.load_results(out)
    assert loaded.kind == "compare" and loaded.status == "completed"
    from strict_json_check import assert_strict_json
    assert assert_strict_json(out) == 2  # comparison.json, provenance.json
    assert all(type(r["n"]) is int and r["n"] == 2 for r in loaded.table)
    assert loaded.to_pandas()["seed"].tolist() == [0, 1, 0, 1]  # the per-run table
    assert [r["controller"] for r in loaded.table] == ["adrc-plus", "pid"]
    assert loaded.table[0]["median"] == summary["cells"]["adrc-plus|circle|nominal"]["median"]
    assert (out / "spec.toml").read_text() == cfg_path.read_text()
    import pyarrow.parquet as pq
    runs = pq.read_table(out / "runs.parquet").to_pydict()
    assert runs["seed"] == [0, 1, 0, 1] and runs["controller"][:2] == ["adrc-plus"] * 2
    assert np.median(runs["ed_ss"][:2]) == pytest.approx(loaded.table[0]["median"], rel=1e-15)
    assert (out / "plots" / "circle-nominal.png").stat().st_size > 1000


def test_compare_axes_have_labels_with_units(monkeypatch):
    """Every axis of the compare plot has a label with a unit in brackets."""
    from bsrtrack.experiments.comparison import render
    saved = []
    monkeypatch.setattr(render, "atomic_savefig", lambda fig, path, **kw: saved.append(fig))
    n = 40
    t = np.linspace(0, 4, n)
    tr = np.zeros((2, n, 10))
    tr[:, :, 0] = t
    tr[:, :, 5] = 0.1 + t
    traces = {("a", "line", "nominal"): tr, ("b", "line", "nominal"): tr * 1.1}

    class _Out:
        def __truediv__(self, other):
            return self

        def mkdir(self, exist_ok=False):
            pass
    render.trace_plots(_Out(), traces, 2)
    (fig,) = saved
    for ax in fig.axes:
        assert "[" in ax.get_xlabel() and "]" in ax.get_xlabel()
        assert "[" in ax.get_ylabel() and "]" in ax.get_ylabel()
    colours = {ln.get_color() for ln in fig.axes[1].get_lines()}
    assert len(colours) == 2


def test_cli_offers_the_formats_save_figures_writes():
    from bsrtrack import cli
    assert cli.FORMATS == plots.FORMATS
