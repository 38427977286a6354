"""The evaluation protocol: draws, cells, distributions, a short run, and ADRC+'s targets
on a small draw set (the full 1,000-draw version: bench or `bsrtrack protocol`)."""

import json

import numpy as np
import pytest
from strict_json_check import assert_strict_json

import bsrtrack
from bsrtrack import simulate_batch
from bsrtrack.errors import ConfigError
from bsrtrack.experiments import protocol as P
from bsrtrack.io import read_json
from bsrtrack.trajectories import Circle


def test_distribution_by_hand():
    ed = np.array([0.001, 0.002, 0.003, 0.2, np.nan])
    ok = np.array([True, True, True, True, False])
    lost = np.array([False, True, False, True, True])  # from the statuses, not from ed
    whole = {"settle_time": np.array([10.0, 20.0, 30.0, np.nan, np.nan]),
             "ed_p95_settled": np.array([0.001, 0.003, 0.002, np.nan, np.nan]),
             "ed_max_settled": np.array([0.002, 0.2, 0.004, np.nan, np.nan]),
             "iae": np.array([1.0, 2.0, 3.0, 4.0, np.nan]),
             "off_path_fraction": np.array([0.0, 0.1, 0.0, 0.5, np.nan])}
    d = P.distribution(ed, ok, lost, whole)
    assert d["n"] == 5 and d["median"] == pytest.approx(0.0025) and d["max"] == 0.2
    assert d["lost"] == pytest.approx(3 / 5) and d["diverged"] == pytest.approx(1 / 5)
    # Two never settled: they count as settling at infinity in the settle quantiles
    # (inverted CDF: the 3rd of 5 is the median).
    assert d["settle_median"] == 30.0 and d["settle_p95"] == np.inf
    assert d["never_settled"] == pytest.approx(2 / 5)
    assert d["p95_settled_median"] == 0.002 and d["max_settled_median"] == 0.004
    assert d["iae_median"] == 2.5 and d["off_path_median"] == 0.05


def test_draws_are_deterministic_and_span_both_directions():
    a, b = P.draws(1000), P.draws(1000)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    f = b["factors"]
    assert f.min() >= 0.5 and f.max() <= 1.5
    assert ((f[:, 0] > f[:, 1]).mean() > 0.4)  # m11 > m22 in about half the draws
    small = P.draws(100)  # a smaller run sees the first draws of a larger one
    for k in a:
        np.testing.assert_array_equal(small[k], a[k][:100])


def test_design_and_held_out_are_disjoint_and_feasible():
    assert not set(P.DESIGN) & set(P.HELD_OUT)
    assert not set(P.DESIGN) & set(P.MISSIONS) and not set(P.HELD_OUT) & set(P.MISSIONS)
    P.check_paths({**P.DESIGN, **P.HELD_OUT, **P.MISSIONS})  # missions: labelled, not refused
    with pytest.raises(ConfigError, match="'spin'.*yaw-rate"):
        P.check_paths({"spin": Circle(radius=0.3, omega=0.5)})


def test_cli_mistakes_exit_2(tmp_path):
    from bsrtrack.cli import main
    assert main(["protocol", "--draws", "0", "--out", str(tmp_path / "x")]) == 2
    assert main(["protocol", "--merge", str(tmp_path / "none"), "--out", str(tmp_path)]) == 2


def test_cell_overrides():
    d = P.draws(4)
    sc = P.base_scenario("circle", P.DESIGN["circle"], "mismatch", P.controllers()["adrc-plus"])
    over = P.cell_overrides(sc, "circle", "mismatch", d, np.arange(4))
    np.testing.assert_allclose(over["plant.m11"], 4.0 * d["factors"][:, 0])
    pose = over["initial.pose"]
    np.testing.assert_allclose(np.hypot(pose[:, 0] - 1.0, pose[:, 1]), d["offset"][:4])
    paper = P.cell_overrides(sc, "circle", "mismatch-paper-pose", d, np.arange(4))
    assert "initial.pose" not in paper and "plant.d22" in paper
    cur = P.cell_overrides(sc, "circle", "current", d, np.arange(4))
    np.testing.assert_allclose(np.hypot(*cur["disturbance.current.velocity"].T), 0.03)


def test_current_feasibility_per_draw():
    # Figure-eight-1.0 moves at 0.035 m/s along +x at w t = pi/4: a 3 cm/s current
    # along +x leaves 5 mm/s through the water there, and the course turns far
    # faster than the yaw limits; the circle (water speed >= 7 cm/s) stays feasible.
    d = {"current_dir": np.array([0.0, np.pi / 2, np.pi, -np.pi / 2])}
    f = P.current_feasible({"circle": P.DESIGN["circle"], "straight": P.DESIGN["straight"],
                            "figure-eight-1.0": P.HELD_OUT["figure-eight-1.0"]}, d, 4)
    assert f["circle"].all() and f["straight"].all()
    assert not f["figure-eight-1.0"][0]


def test_current_split_by_hand():
    ed = np.array([0.01, 0.2, 0.02, 0.3])
    ok = np.array([True, True, True, False])
    whole = {"lost": np.array([False, True, False, True])}
    results = {("adrc-plus", "p", "current"): (ed, ok, whole),
               ("adrc-plus", "p", "nominal"): (ed, ok, whole)}
    split = P.current_split(results, {"p": np.array([True, True, False, False])})
    assert list(split) == ["adrc-plus|p"]
    v = split["adrc-plus|p"]
    assert v["n"] == 4 and v["infeasible"] == 0.5 and v["max_feasible"] == 0.2
    assert v["lost_feasible"] == 0.5 and v["lost_infeasible"] == 0.5


def test_short_protocol_run_in_two_parts(tmp_path, monkeypatch):
    monkeypatch.setattr(P, "DESIGN", {"straight": P.DESIGN["straight"]})
    monkeypatch.setattr(P, "HELD_OUT", {"figure-eight-1.0": P.HELD_OUT["figure-eight-1.0"]})
    monkeypatch.setattr(P, "MISSIONS", {"rounded-square": P.MISSIONS["rounded-square"]})
    monkeypatch.setattr(P, "SETS", (("held-out", P.HELD_OUT), ("missions", P.MISSIONS),
                                    ("design", P.DESIGN)))
    monkeypatch.setattr(P, "MISSION_DURATION", 40.0)
    monkeypatch.setattr(P, "DURATION", 40.0)
    monkeypatch.setattr(P, "WINDOW", 10.0)
    a = P.evaluate(tmp_path / "a", draws_n=8, nmpc=False, paths="design", progress=None)
    b = P.evaluate(tmp_path / "b", draws_n=8, nmpc=False, paths="held-out", progress=None)
    s = P.merge(tmp_path / "a", tmp_path / "b", progress=None)
    # (as JSON: a cell where no draw settled has NaN medians, which == never matches)
    assert json.dumps(s["cells"], sort_keys=True) == json.dumps({**a["cells"], **b["cells"]},
                                                                sort_keys=True)
    saved = read_json(tmp_path / "a" / "protocol.json")
    assert json.dumps(saved["cells"], sort_keys=True) == json.dumps(s["cells"], sort_keys=True)
    assert "held-out|adrc-plus|camera" in saved["pooled"]
    assert assert_strict_json(tmp_path) == 4  # protocol.json and provenance.json of a and b
    # Read back: the summary, a row per cell and a row per run, which make the cells again.
    res = bsrtrack.load_results(tmp_path / "a")
    assert res.kind == "protocol" and res.status == "completed"
    runs = res.to_pandas()
    assert len(runs) == 8 * len(s["cells"])
    assert set(runs["set"]) <= {"design", "held-out", "missions"} and "design" in set(runs["set"])
    assert runs["draw"].dtype == "int64" and runs["failed_solves"].isna().all()
    for (c, p, k), g in runs.groupby(["controller", "path", "condition"]):
        assert list(g["draw"]) == list(range(8)) == list(g["seed"])
        lost = (g["outcome"] != "tracking").to_numpy()
        whole = {"lost": lost, **{w: g[w].to_numpy() for w in P.WHOLE_RUN}}
        dist = P.distribution(g["ed_ss"].to_numpy(), g["completed"].to_numpy(), lost, whole)
        assert json.dumps(dist, sort_keys=True) == json.dumps(s["cells"][f"{c}|{p}|{k}"],
                                                              sort_keys=True)
    cell = next(r for r in res.table if r["controller"] == "pid" and r["path"] == "straight"
                and r["condition"] == "camera")
    assert cell["n"] == 8 and cell["median"] == s["cells"]["pid|straight|camera"]["median"]
    assert "adrc-plus|figure-eight-1.0|camera" in s["cells"]
    assert "adrc-plus|straight|mismatch-paper-pose" in s["cells"]
    assert "figure-eight-1.0|mismatch-paper-pose" not in " ".join(s["cells"])
    assert "adrc-plus|rounded-square|camera" in s["cells"]
    assert not saved["feasibility"]["rounded-square"]["feasible"]
    assert saved["feasibility"]["rounded-square"]["shaping"]["feasible"]
    assert "settle_median" in s["cells"]["nmpc|rounded-square|nominal".replace("nmpc", "pid")]
    text = (tmp_path / "a" / "PROTOCOL.md").read_text()
    assert text.index("## Held-out paths pooled") < text.index("## Design paths pooled")
    assert "## Where the current makes the path infeasible" in text
    assert set(saved["current_split"]) == {"adrc-plus|straight", "adrc-plus|figure-eight-1.0",
                                           "adrc|straight", "adrc|figure-eight-1.0",
                                           "pid|straight", "pid|figure-eight-1.0",
                                           "smc|straight", "smc|figure-eight-1.0",
                                           *(f"{c}|rounded-square"
                                             for c in ("adrc", "adrc-plus", "pid", "smc"))}
    assert (tmp_path / "a" / "ecdf-held-out.png").stat().st_size > 0
    assert (tmp_path / "a" / "ecdf-settle-missions.png").stat().st_size > 0
    assert "## Held-out missions pooled" in text and "## Missions: feasibility and shaping" in text
    with pytest.raises(ConfigError, match="different draw sets"):
        P.evaluate(tmp_path / "c", draws_n=4, nmpc=False, paths="held-out", progress=None)
        P.merge(tmp_path / "a", tmp_path / "c", progress=None)


@pytest.mark.parametrize("path", ["straight", "circle"])
def test_adrc_plus_keeps_the_path_under_random_mismatch(path):
    """60 draws (the first ones of the protocol's draw set), drawn poses: none lost, and
    every draw within 5 cm (the slowest converge from a start facing away from the path)."""
    d = P.draws(60)
    idx = np.arange(60)
    sc = P.base_scenario(path, P.DESIGN[path], "mismatch", P.controllers()["adrc-plus"])
    b = simulate_batch(sc, idx, P.cell_overrides(sc, path, "mismatch", d, idx))
    dist = P.batch_distribution(b)
    assert dist["lost"] == 0.0 and dist["max"] < 0.05


def test_without_surge_shaping_adrc_plus_loses_the_tight_circle():
    """The mechanism: without the surge gate and speed margin the robot outruns its
    yaw authority on a tight circle under random mismatch (m11 > m22, low d22)."""
    import dataclasses
    d = P.draws(200)
    idx = np.arange(200)
    cfg = P.controllers(tuned=False)["adrc-plus"]  # the hand-set gains, as they were designed
    lost = {}
    for name, c in (("shaped", cfg), ("plain", dataclasses.replace(cfg, surge_gate=0.0,
                                                                    speed_margin=0.0))):
        sc = P.base_scenario("circle-0.5", P.DESIGN["circle-0.5"], "mismatch", c)
        b = simulate_batch(sc, idx, P.cell_overrides(sc, "circle-0.5", "mismatch", d, idx))
        lost[name] = P.batch_distribution(b)["lost"]
    assert lost["plain"] >= 0.02 and lost["shaped"] <= 0.005


@pytest.mark.slow
@pytest.mark.parametrize("path,condition,max_lost,max_p99", [
    # The p99 <= 5 mm (measured: 2.0 mm on the line, 2.5 mm on the circle).
    ("straight", "mismatch", 0.0, 0.005), ("circle", "mismatch", 0.0, 0.005),
    ("straight", "mismatch-paper-pose", 0.0, 0.005),
    ("circle", "mismatch-paper-pose", 0.0, 0.005), ("circle-0.5", "mismatch", 0.005, None)])
def test_adrc_plus_targets_over_1000_draws(path, condition, max_lost, max_p99):
    """The issue's targets on the protocol's own 1,000 draws (never tuned on)."""
    d = P.draws(1000)
    idx = np.arange(1000)
    sc = P.base_scenario(path, P.DESIGN[path], condition, P.controllers()["adrc-plus"])
    b = simulate_batch(sc, idx, P.cell_overrides(sc, path, condition, d, idx))
    dist = P.batch_distribution(b)
    assert dist["lost"] <= max_lost
    if max_p99 is not None:
        assert dist["p99"] <= max_p99


@pytest.mark.slow
def test_adrc_plus_in_a_current_on_the_circle_over_1000_draws():
    """The issue's 10 mm in a 3 cm/s current on the R = 1 m circle, every draw (measured:
    max 7.8 mm)."""
    d, idx = P.draws(1000), np.arange(1000)
    sc = P.base_scenario("circle", P.DESIGN["circle"], "current", P.controllers()["adrc-plus"])
    b = simulate_batch(sc, idx, P.cell_overrides(sc, "circle", "current", d, idx))
    dist = P.batch_distribution(b)
    assert dist["lost"] == 0.0 and dist["max"] <= 0.010


def test_cells_on_a_dask_scheduler_equal_the_local_run():
    from distributed import LocalCluster
    paths = {"straight": P.DESIGN["straight"]}
    d = P.draws(2)
    local, cost = P.run_compiled(paths, 2, d)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=":0") as cluster:
        remote, _ = P.run_compiled(paths, 2, d, scheduler=cluster.scheduler_address)
    assert local.keys() == remote.keys() and len(local) == 4 * 5
    for k in local:
        np.testing.assert_array_equal(local[k][0], remote[k][0])
        np.testing.assert_array_equal(local[k][1], remote[k][1])
    assert {v["runs"] for v in cost.values()} == {10}


def test_nmpc_ablation_varies_the_shipped_nmpc(tmp_path, monkeypatch):
    monkeypatch.setattr(P, "DURATION", 30.0)
    monkeypatch.setattr(P, "WINDOW", 10.0)
    rows = P.nmpc_ablation(tmp_path / "abl", n=2, workers=1, progress=None, variants=[0, 6])
    assert [r["options"] for r in rows] == [{}, {"r_rate_scale": 0.1}]
    base, scaled = (r["straight"]["median"] for r in rows)
    assert np.isfinite(base) and np.isfinite(scaled) and base != scaled
    assert assert_strict_json(tmp_path / "abl") == 2
    assert bsrtrack.load_results(tmp_path / "abl").summary["variants"][1]["options"] == \
        {"r_rate_scale": 0.1}
    text = (tmp_path / "abl" / "NMPC_ABLATION.md").read_text()
    assert "force-change weight / 10" in text and "compiled: bench/nmpc_speed.py" in text
