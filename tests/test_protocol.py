"""The evaluation protocol (the ``protocol`` spec of one comparison): draws, cells,
distributions, a short run in two parts merged, and ADRC+'s targets on a small draw set
(the full 1,000-draw version: ``bsrtrack compare``)."""

import dataclasses
import json

import numpy as np
import pytest
from strict_json_check import assert_strict_json

import bsrtrack
from bsrtrack import simulate_batch
from bsrtrack.errors import ConfigError
from bsrtrack.experiments import protocol as P
from bsrtrack.experiments.comparison import definitions as D
from bsrtrack.experiments.comparison import runner as R
from bsrtrack.experiments.comparison.spec import load_spec
from bsrtrack.io import read_json

PROTOCOL = load_spec("protocol")

#: The protocol's conditions on three paths (one per set), short runs.
SHORT = """
[comparison]
title = "Short protocol"
base = "adrc-plus-straight"
draws = 8
duration = 40.0
window = 10.0
lost = 0.15
[controllers.adrc]
preset = "tuned-adrc"
[controllers.adrc-plus]
preset = "tuned-adrc-plus"
[controllers.pid]
preset = "tuned-pid"
[controllers.smc]
preset = "tuned-smc"
[paths.straight]
initial = [-1.0, -2.0, 0.7853981633974483]
[paths."figure-eight-1.0"]
[paths.rounded-square]
duration = 40.0
[conditions.nominal]
draw = ["pose"]
[conditions.mismatch]
draw = ["plant", "pose"]
[conditions.current]
draw = ["current", "pose"]
[conditions.camera]
draw = ["pose"]
set = ["camera.noise=[0.003, 0.003, 0.005]", "camera.latency=2"]
[conditions.mismatch-paper-pose]
draw = ["plant"]
paths = ["straight"]
"""


def _spec(tmp_path, text=SHORT, name="short.toml"):
    path = tmp_path / name
    path.write_text(text)
    return load_spec(path)


def test_distribution_by_hand():
    ed = np.array([0.001, 0.002, 0.003, 0.2, np.nan])
    ok = np.array([True, True, True, True, False])
    lost = np.array([False, True, False, True, True])  # from the statuses, not from ed
    whole = {"settle_time": np.array([10.0, 20.0, 30.0, np.nan, np.nan]),
             "ed_p95_settled": np.array([0.001, 0.003, 0.002, np.nan, np.nan]),
             "ed_max_settled": np.array([0.002, 0.2, 0.004, np.nan, np.nan]),
             "iae": np.array([1.0, 2.0, 3.0, 4.0, np.nan]),
             "off_path_fraction": np.array([0.0, 0.1, 0.0, 0.5, np.nan])}
    d = R.distribution(ed, ok, lost, whole)
    assert d["n"] == 5 and d["median"] == pytest.approx(0.0025) and d["max"] == 0.2
    assert d["lost"] == pytest.approx(3 / 5) and d["diverged"] == pytest.approx(1 / 5)
    # Two never settled: they count as settling at infinity in the settle quantiles
    # (inverted CDF: the 3rd of 5 is the median).
    assert d["settle_median"] == 30.0 and d["settle_p95"] == np.inf
    assert d["never_settled"] == pytest.approx(2 / 5)
    assert d["p95_settled_median"] == 0.002 and d["max_settled_median"] == 0.004
    assert d["iae_median"] == 2.5 and d["off_path_median"] == 0.05


def test_draws_are_deterministic_and_span_both_directions():
    a, b = D.draws(1000), D.draws(1000)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    f = b["factors"]
    assert f.min() >= 0.5 and f.max() <= 1.5
    assert ((f[:, 0] > f[:, 1]).mean() > 0.4)  # m11 > m22 in about half the draws
    small = D.draws(100)  # a smaller run sees the first draws of a larger one
    for k in a:
        np.testing.assert_array_equal(small[k], a[k][:100])


def test_the_protocol_spec_is_the_catalogue_by_set():
    assert not set(D.DESIGN) & set(D.HELD_OUT)
    assert not set(D.DESIGN) & set(D.MISSIONS) and not set(D.HELD_OUT) & set(D.MISSIONS)
    assert list(PROTOCOL.paths) == list(D.CATALOGUE)
    for name, entry in PROTOCOL.paths.items():
        assert entry.set == D.SET_OF[name] and entry.trajectory is D.CATALOGUE[name]
        assert PROTOCOL.duration_of(name) == (240.0 if name in D.MISSIONS else 150.0)
    assert (PROTOCOL.draws, PROTOCOL.seed, PROTOCOL.window, PROTOCOL.lost) == \
        (1000, 12345, 30.0, 0.15)
    assert PROTOCOL.draws_of("nmpc") == 100 and PROTOCOL.draws_of("adrc") == 1000
    cells = list(PROTOCOL.cells())
    assert len(cells) == 15 * 4 + 2 and ("circle", "mismatch-paper-pose") in cells
    assert ("circle-0.5", "mismatch-paper-pose") not in cells
    R.check_paths(PROTOCOL)  # missions: labelled, not refused


def test_an_infeasible_path_is_refused(tmp_path):
    spin = SHORT.replace('[paths."figure-eight-1.0"]\n',
                         '[paths.spin]\nset = "held-out"\nkind = "circle"\nradius = 0.3\n'
                         'omega = 0.5\n')
    with pytest.raises(ConfigError, match="'spin'.*yaw-rate"):
        R.check_paths(_spec(tmp_path, spin))


def test_the_cell_scenario_is_the_protocols():
    """The paper's start poses, the nominal model, the camera's overrides, the runs' length."""
    cfg = PROTOCOL.controllers["adrc-plus"].config
    sc = R.cell_scenario(PROTOCOL, cfg, "circle", "mismatch-paper-pose")
    assert sc.initial.pose == (0.0, 0.0, 0.0) and sc.model == bsrtrack.BSRParams()
    assert sc.trajectory is D.DESIGN["circle"] and sc.controller is cfg
    assert sc.simulation.duration == 150.0 and sc.simulation.steady_window == 30.0
    cam = R.cell_scenario(PROTOCOL, cfg, "lawnmower", "camera")
    assert cam.simulation.duration == 240.0 and cam.camera.latency == 2
    assert cam.camera.noise == (0.003, 0.003, 0.005)
    # The earlier name builds the same scenario.
    assert P.base_scenario("circle", D.DESIGN["circle"], "mismatch-paper-pose", cfg) == sc


def test_the_earlier_names_run_the_same_cells():
    """`bsrtrack.experiments.protocol` (studies use it): the spec's values and the same cells."""
    assert (P.DURATION, P.WINDOW, P.LOST, P.MISSION_DURATION, P.CURRENT_SPEED) == \
        (150.0, 30.0, 0.15, 240.0, 0.03)
    assert P.CONDITIONS == tuple(PROTOCOL.conditions) and P.PAPER_POSE_PATHS == \
        ("straight", "circle")
    assert list(P.cells(["circle", "lawnmower"])) == \
        list(PROTOCOL.select(paths=["circle", "lawnmower"]).cells())
    d = D.draws(3)
    cfg = PROTOCOL.controllers["pid"].config
    ed, ok, whole, failed, _ = P._cell(cfg, "sinusoid-0.5", D.HELD_OUT["sinusoid-0.5"], "current",
                                       3, d)
    cell = R.run_cell(PROTOCOL, "pid", "sinusoid-0.5", "current", 3, d)
    np.testing.assert_array_equal(ed, cell["metrics"]["ed_ss"])
    np.testing.assert_array_equal(whole["iae"], cell["metrics"]["iae"])
    assert np.isnan(failed).all()  # PID solves nothing
    sc = P.base_scenario("sinusoid-0.5", D.HELD_OUT["sinusoid-0.5"], "current", cfg)
    over = P.cell_overrides(sc, "sinusoid-0.5", "current", d, np.arange(3))
    b = simulate_batch(sc, np.arange(3), over, progress=False)
    np.testing.assert_array_equal(b.metrics["ed_ss"], ed)


def test_cell_overrides():
    d = D.draws(4)
    sc = R.cell_scenario(PROTOCOL, PROTOCOL.controllers["adrc-plus"].config, "circle",
                         "mismatch")
    over = R.draw_overrides(PROTOCOL, sc, "mismatch", d, np.arange(4))
    np.testing.assert_allclose(over["plant.m11"], 4.0 * d["factors"][:, 0])
    pose = over["initial.pose"]
    np.testing.assert_allclose(np.hypot(pose[:, 0] - 1.0, pose[:, 1]), d["offset"][:4])
    paper = R.draw_overrides(PROTOCOL, sc, "mismatch-paper-pose", d, np.arange(4))
    assert "initial.pose" not in paper and "plant.d22" in paper
    cur = R.draw_overrides(PROTOCOL, sc, "current", d, np.arange(4))
    np.testing.assert_allclose(np.hypot(*cur["disturbance.current.velocity"].T), 0.03)
    assert set(R.draw_overrides(PROTOCOL, sc, "camera", d, np.arange(4))) == {"initial.pose"}


def test_current_feasibility_per_draw():
    # Figure-eight-1.0 moves at 0.035 m/s along +x at w t = pi/4: a 3 cm/s current
    # along +x leaves 5 mm/s through the water there, and the course turns far
    # faster than the yaw limits; the circle (water speed >= 7 cm/s) stays feasible.
    d = {"current_dir": np.array([0.0, np.pi / 2, np.pi, -np.pi / 2])}
    f = R.current_feasible(PROTOCOL.select(paths=["circle", "straight", "figure-eight-1.0"]),
                           d, 4)
    assert f["circle"].all() and f["straight"].all()
    assert not f["figure-eight-1.0"][0]


def test_current_split_by_hand():
    ed = np.array([0.01, 0.2, 0.02, 0.3])
    ok = np.array([True, True, True, False])
    whole = {"lost": np.array([False, True, False, True])}
    results = {("adrc-plus", "p", "current"): (ed, ok, whole),
               ("adrc-plus", "p", "nominal"): (ed, ok, whole)}
    split = R.current_split(results, {"p": np.array([True, True, False, False])})
    assert list(split) == ["adrc-plus|p"]
    v = split["adrc-plus|p"]
    assert v["n"] == 4 and v["infeasible"] == 0.5 and v["max_feasible"] == 0.2
    assert v["lost_feasible"] == 0.5 and v["lost_infeasible"] == 0.5


def test_short_protocol_run_in_two_parts(tmp_path):
    spec = _spec(tmp_path)
    a = R.run_comparison(spec.select(sets=["design"]), tmp_path / "a", progress=None)
    b = R.run_comparison(spec.select(sets=["held-out", "missions"]), tmp_path / "b",
                         progress=None)
    s = R.merge(tmp_path / "a", tmp_path / "b", progress=None)
    # (as JSON: a cell where no draw settled has NaN medians, which == never matches)
    assert json.dumps(s["cells"], sort_keys=True) == json.dumps({**a["cells"], **b["cells"]},
                                                                sort_keys=True)
    saved = read_json(tmp_path / "a" / "comparison.json")
    assert json.dumps(saved["cells"], sort_keys=True) == json.dumps(s["cells"], sort_keys=True)
    assert "held-out|adrc-plus|camera" in saved["pooled"]
    assert saved["design"] == ["straight"] and saved["missions"] == ["rounded-square"]
    assert assert_strict_json(tmp_path) == 4  # comparison.json and provenance.json of a and b
    # Read back: the summary, a row per cell and a row per run, which make the cells again.
    res = bsrtrack.load_results(tmp_path / "a")
    assert res.kind == "compare" and res.status == "completed"
    runs = res.to_pandas()
    assert len(runs) == 8 * len(s["cells"])
    assert set(runs["set"]) == {"design", "held-out", "missions"}
    assert runs["draw"].dtype == "int64" and runs["failed_solves"].isna().all()
    for col in ("controller", "path", "set", "condition", "draw", "seed", "status", "ed_ss",
                "ed_rmse", "settle_time", "iae", "failed_solves"):
        assert col in runs.columns, col
    for (c, p, k), g in runs.groupby(["controller", "path", "condition"]):
        assert list(g["draw"]) == list(range(8)) == list(g["seed"])
        lost = (g["status"] != "tracking").to_numpy()
        ok = g["status"].isin(["tracking", "lost"]).to_numpy()
        whole = {"lost": lost, **{w: g[w].to_numpy() for w in D.WHOLE_RUN}}
        dist = R.distribution(g["ed_ss"].to_numpy(), ok, lost, whole)
        assert json.dumps(dist, sort_keys=True) == json.dumps(s["cells"][f"{c}|{p}|{k}"],
                                                              sort_keys=True)
    cell = next(r for r in res.table if r["controller"] == "pid" and r["path"] == "straight"
                and r["condition"] == "camera")
    assert cell["n"] == 8 and cell["median"] == s["cells"]["pid|straight|camera"]["median"]
    assert cell["set"] == "design"
    assert "adrc-plus|figure-eight-1.0|camera" in s["cells"]
    assert "adrc-plus|straight|mismatch-paper-pose" in s["cells"]
    assert "figure-eight-1.0|mismatch-paper-pose" not in " ".join(s["cells"])
    assert "adrc-plus|rounded-square|camera" in s["cells"]
    assert not saved["feasibility"]["rounded-square"]["feasible"]
    assert saved["feasibility"]["rounded-square"]["shaping"]["feasible"]
    assert "settle_median" in s["cells"]["pid|rounded-square|nominal"]
    text = (tmp_path / "a" / "COMPARISON.md").read_text()
    assert text.startswith("# Short protocol\n")
    assert text.index("## Held-out paths pooled") < text.index("## Design paths pooled")
    assert "## Where the current makes the path infeasible" in text
    assert set(saved["current_split"]) == {f"{c}|{p}" for c in ("adrc", "adrc-plus", "pid", "smc")
                                           for p in ("straight", "figure-eight-1.0",
                                                     "rounded-square")}
    assert (tmp_path / "a" / "ecdf-held-out.png").stat().st_size > 0
    assert (tmp_path / "a" / "ecdf-settle-missions.png").stat().st_size > 0
    assert "## Held-out missions pooled" in text and "## Missions: feasibility and shaping" in text
    assert (tmp_path / "a" / "spec.toml").read_text() == SHORT
    R.run_comparison(spec.with_draws(4).select(sets=["held-out"]), tmp_path / "c",
                     progress=None)
    with pytest.raises(ConfigError, match="different draw sets"):
        R.merge(tmp_path / "a", tmp_path / "c", progress=None)


def test_the_seed_changes_the_draws_not_the_cells(tmp_path):
    spec = _spec(tmp_path).select(["adrc-plus"], ["straight"]).with_draws(3)
    one = R.run_compiled(spec)
    again = R.run_compiled(spec)
    other = R.run_compiled(spec.with_draws(seed=7))
    key = ("adrc-plus", "straight", "mismatch")
    np.testing.assert_array_equal(one[key]["metrics"]["ed_ss"], again[key]["metrics"]["ed_ss"])
    assert not np.array_equal(one[key]["metrics"]["ed_ss"], other[key]["metrics"]["ed_ss"])
    with pytest.raises(ConfigError, match=r"^--seed must be an integer from 0 to"):
        spec.with_draws(seed=-1)


@pytest.mark.parametrize("path", ["straight", "circle"])
def test_adrc_plus_keeps_the_path_under_random_mismatch(path):
    """60 draws (the first ones of the protocol's draw set), drawn poses: none lost, and
    every draw within 5 cm (the slowest converge from a start facing away from the path)."""
    ed, ok, whole = R._triple(R.run_cell(PROTOCOL, "adrc-plus", path, "mismatch", 60))
    dist = R.distribution(ed, ok, whole["lost"], whole)
    assert dist["n"] == 60 and dist["lost"] == 0.0 and dist["max"] < 0.05


def test_without_surge_shaping_adrc_plus_loses_the_tight_circle():
    """The mechanism: without the surge gate and speed margin the robot outruns its
    yaw authority on a tight circle under random mismatch (m11 > m22, low d22)."""
    d = D.draws(200)
    idx = np.arange(200)
    cfg = D.controllers(tuned=False)["adrc-plus"]  # the hand-set gains, as they were designed
    lost = {}
    for name, c in (("shaped", cfg), ("plain", dataclasses.replace(cfg, surge_gate=0.0,
                                                                    speed_margin=0.0))):
        sc = R.cell_scenario(PROTOCOL, c, "circle-0.5", "mismatch")
        b = simulate_batch(sc, idx, R.draw_overrides(PROTOCOL, sc, "mismatch", d, idx))
        lost[name] = R.batch_distribution(b)["lost"]
    assert lost["plain"] >= 0.02 and lost["shaped"] <= 0.005


@pytest.mark.slow
@pytest.mark.parametrize("path,condition,max_lost,max_p99", [
    # The p99 <= 5 mm (measured: 2.0 mm on the line, 2.5 mm on the circle).
    ("straight", "mismatch", 0.0, 0.005), ("circle", "mismatch", 0.0, 0.005),
    ("straight", "mismatch-paper-pose", 0.0, 0.005),
    ("circle", "mismatch-paper-pose", 0.0, 0.005), ("circle-0.5", "mismatch", 0.005, None)])
def test_adrc_plus_targets_over_1000_draws(path, condition, max_lost, max_p99):
    """ADRC+'s targets on the protocol's own 1,000 draws (never tuned on)."""
    ed, ok, whole = R._triple(R.run_cell(PROTOCOL, "adrc-plus", path, condition, 1000))
    dist = R.distribution(ed, ok, whole["lost"], whole)
    assert dist["lost"] <= max_lost
    if max_p99 is not None:
        assert dist["p99"] <= max_p99


@pytest.mark.slow
def test_adrc_plus_in_a_current_on_the_circle_over_1000_draws():
    """10 mm in a 3 cm/s current on the R = 1 m circle, every draw (measured: max 7.8 mm)."""
    ed, ok, whole = R._triple(R.run_cell(PROTOCOL, "adrc-plus", "circle", "current", 1000))
    dist = R.distribution(ed, ok, whole["lost"], whole)
    assert dist["lost"] == 0.0 and dist["max"] <= 0.010


def test_cells_on_a_dask_scheduler_equal_the_local_run():
    from distributed import LocalCluster
    spec = PROTOCOL.select(["adrc", "adrc-plus", "pid", "smc"], ["straight"]).with_draws(2)
    local = R.run_compiled(spec)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=":0") as cluster:
        remote = R.run_compiled(spec, scheduler=cluster.scheduler_address)
    assert local.keys() == remote.keys() and len(local) == 4 * 5
    for k in local:
        np.testing.assert_array_equal(local[k]["metrics"]["ed_ss"], remote[k]["metrics"]["ed_ss"])
        np.testing.assert_array_equal(local[k]["status"], remote[k]["status"])
    assert {len(v["status"]) for v in local.values()} == {2}


def test_nmpc_ablation_varies_the_shipped_nmpc(tmp_path):
    from bsrtrack.experiments.nmpc_ablation import nmpc_ablation
    spec = dataclasses.replace(PROTOCOL, duration=30.0, window=10.0)
    rows = nmpc_ablation(tmp_path / "abl", n=2, workers=1, progress=None, variants=[0, 6],
                         spec=spec)
    assert [r["options"] for r in rows] == [{}, {"r_rate_scale": 0.1}]
    base, scaled = (r["straight"]["median"] for r in rows)
    assert np.isfinite(base) and np.isfinite(scaled) and base != scaled
    assert assert_strict_json(tmp_path / "abl") == 2
    assert bsrtrack.load_results(tmp_path / "abl").summary["variants"][1]["options"] == \
        {"r_rate_scale": 0.1}
    text = (tmp_path / "abl" / "NMPC_ABLATION.md").read_text()
    assert "force-change weight / 10" in text and "compiled: bench/nmpc_speed.py" in text
