"""Sweeps on Dask: specs, sampled points, row-for-row equality with simulate_batch, resume,
and real scheduler / worker / client processes killed mid-sweep."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pd = pytest.importorskip("pandas")
pytest.importorskip("distributed")

from strict_json_check import assert_strict_json  # noqa: E402

import bsrtrack  # noqa: E402
from bsrtrack import ConfigError, simulate_batch  # noqa: E402
from bsrtrack.cli import main  # noqa: E402
from bsrtrack.experiments.sweep import load_sweep_spec, plan_sweep, run_sweep  # noqa: E402
from bsrtrack.experiments.sweep_report import load_runs, sweep_report  # noqa: E402

SHORT = ["simulation.duration=10", "simulation.steady_window=4"]


def spec_dict(**sweep):
    base = {"scenario": "paper-circle-los", "set": SHORT, "seeds": 2, "chunk": 5,
            "vary": {"plant.m11": [3.0, 5.0], "plant.d22": {"low": 4.0, "high": 12.0, "num": 2},
                     "disturbance.current.velocity": [[0.0, 0.0], [0.02, -0.01]]}}
    base.update(sweep)
    return {"sweep": base}


def write_spec(path, **sweep):
    d = spec_dict(**sweep)["sweep"]
    lines = ["[sweep]"]
    for k, v in d.items():
        if k != "vary":
            lines.append(f"{k} = {json.dumps(v)}")
    lines.append("[sweep.vary]")
    for k, v in d["vary"].items():
        if isinstance(v, dict):
            v = "{ " + ", ".join(f"{a} = {json.dumps(b)}" for a, b in v.items()) + " }"
        else:
            v = json.dumps(v)
        lines.append(f'"{k}" = {v}')
    path.write_text("\n".join(lines) + "\n")
    return path


def expected_frame(plan):
    """The sweep's runs through one in-process simulate_batch."""
    over, seeds, _ = plan.run_overrides(0, plan.n_runs)
    batch = simulate_batch(plan.scenario, seeds, over)
    cols = plan.run_table()
    from bsrtrack.experiments.sweep import rows_from_batch
    cols.update(rows_from_batch(batch))
    return pd.DataFrame(cols)


def assert_same_rows(df, plan):
    exp = expected_frame(plan)
    assert list(df["run"]) == list(range(plan.n_runs))  # every run exactly once
    assert list(df.columns) == list(exp.columns)
    pd.testing.assert_frame_equal(df.reset_index(drop=True), exp, check_exact=True)


@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=":0") as cluster, Client(cluster) as c:
        yield c


# --- specs and points ------------------------------------------------------------

def test_grid_is_the_product_of_levels_point_major():
    plan = plan_sweep(load_sweep_spec(spec_dict()))
    assert plan.n_points == 8 and plan.n_runs == 16 and plan.n_chunks == 4
    assert plan.values["plant.m11"].tolist() == [3.0] * 4 + [5.0] * 4
    assert plan.values["plant.d22"].tolist() == [4.0, 4.0, 12.0, 12.0] * 2
    assert plan.values["disturbance.current.velocity"][1].tolist() == [0.02, -0.01]
    t = plan.run_table(5, 9)
    assert t["run"].tolist() == [5, 6, 7, 8]
    assert t["point"].tolist() == [2, 3, 3, 4]
    assert t["seed"].tolist() == [1, 0, 1, 0]
    assert t["disturbance.current.velocity[1]"].tolist() == [0.0, -0.01, -0.01, 0.0]


@pytest.mark.parametrize("sampler", ["random", "sobol", "latin"])
def test_sampled_points_are_deterministic_from_the_spec_seed(sampler):
    vary = {"plant.m11": {"low": 2.0, "high": 6.0}, "controller.yaw.kp": {"low": 0.01,
            "high": 1.0, "log": True}, "camera.latency": {"low": 0, "high": 3},
            "initial.pose": {"low": [-0.1, -0.1, -0.5], "high": [0.1, 0.1, 0.5]},
            "propellers.fail_index": [0, 3]}
    a = plan_sweep(load_sweep_spec(spec_dict(sampler=sampler, points=16, seed=3, vary=vary)))
    b = plan_sweep(load_sweep_spec(spec_dict(sampler=sampler, points=16, seed=3, vary=vary)))
    c = plan_sweep(load_sweep_spec(spec_dict(sampler=sampler, points=16, seed=4, vary=vary)))
    for k in vary:
        np.testing.assert_array_equal(a.values[k], b.values[k])
    assert not np.array_equal(a.values["plant.m11"], c.values["plant.m11"])
    m11, kp = a.values["plant.m11"], a.values["controller.yaw.kp"]
    assert m11.min() >= 2.0 and m11.max() <= 6.0 and kp.min() >= 0.01 and kp.max() <= 1.0
    assert a.values["camera.latency"].dtype.kind == "i"
    assert set(a.values["propellers.fail_index"]) <= {0, 3}
    assert a.values["initial.pose"].shape == (16, 3)
    if sampler == "latin":  # one point in each of the 16 strata of every dimension
        assert sorted(np.floor((m11 - 2.0) / 4.0 * 16).astype(int)) == list(range(16))


@pytest.mark.parametrize("sweep, message", [
    ({"vary": {"plant.m99": [1.0]}}, 'sweep.vary."plant.m99": no such scenario key'),
    ({"vary": {"plant.m11": [-1.0, 4.0]}}, 'sweep.vary."plant.m11": '),
    ({"vary": {"plant.m11": {"low": 1.0, "high": 2.0}}}, "needs num = N"),
    ({"vary": {"simulation.duration": [10.0, 20.0]}}, 'sweep.vary."simulation.duration": '),
    ({"sampler": "halton"}, "sweep.sampler must be one of 'grid', 'random', 'sobol', 'latin'"),
    ({"points": 10}, "sweep.points: applies to random"),
    ({"seeds": 0}, "sweep.seeds must be an integer from 1 to"),
    ({"seeds": 2.5}, "sweep.seeds must be an integer, got 2.5"),
    ({"colour": 1}, "unknown key sweep.colour; valid keys of sweep: chunk, first_seed,"),
    ({"set": "plant.m11=2"}, "sweep.set must be a list of strings"),
    ({"vary": {"initial.pose": [[0.0, 0.0]]}}, "each value must be a list of 3 numbers"),
])
def test_spec_mistakes_are_one_line_naming_the_key(sweep, message):
    with pytest.raises(ConfigError) as exc:
        load_sweep_spec(spec_dict(**sweep))
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_cli_spec_mistake_exits_2(tmp_path, capsys):
    spec = write_spec(tmp_path / "s.toml", seeds=-1)
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "sweep.seeds must be an integer from 1 to" in err


# --- running on a local cluster ------------------------------------------------------

def test_sweep_equals_simulate_batch_row_for_row_and_resumes_missing_chunks(tmp_path, client):
    spec = load_sweep_spec(spec_dict())
    out = run_sweep(spec, tmp_path / "s", client=client, progress=False)
    plan = plan_sweep(spec)
    df = load_runs(out)
    assert_same_rows(df, plan)
    res = bsrtrack.load_results(out)
    assert res.kind == "sweep" and res.status == "completed" and res.summary["n_runs"] == plan.n_runs
    pd.testing.assert_frame_equal(res.to_pandas(), df, check_exact=True)
    assert assert_strict_json(out) == 1
    assert (out / "summary.md").is_file()
    assert len(list((out / "figures").glob("heatmap-lost-*.png"))) == 3
    # Chunks 1 and 3 lost: resume runs only those and the dataset is the same again.
    stamps = {p.name: p.stat().st_mtime_ns for p in (out / "runs").iterdir()}
    (out / "runs" / "chunk-000001.parquet").unlink()
    (out / "runs" / "chunk-000003.parquet").unlink()
    partial = bsrtrack.load_results(out)
    lost = sum(hi - lo for lo, hi in (plan.chunk_runs(1), plan.chunk_runs(3)))
    assert partial.status == "partial" and partial.runs_table.num_rows == plan.n_runs - lost
    run_sweep(spec, out, client=client, resume=True, progress=False, report=False)
    after = {p.name: p.stat().st_mtime_ns for p in (out / "runs").iterdir()}
    assert after["chunk-000000.parquet"] == stamps["chunk-000000.parquet"]
    assert after["chunk-000001.parquet"] != stamps["chunk-000001.parquet"]
    assert_same_rows(load_runs(out), plan)


def test_existing_sweep_is_not_overwritten_and_a_different_spec_is_refused(tmp_path, client,
                                                                           capsys):
    spec = write_spec(tmp_path / "s.toml")
    out = tmp_path / "o"
    run_sweep(load_sweep_spec(spec), out, client=client, progress=False, report=False)
    assert main(["sweep", str(spec), "--out", str(out)]) == 2
    assert "already holds a sweep; pass --resume" in capsys.readouterr().err
    other = write_spec(tmp_path / "t.toml", seeds=3)
    assert main(["sweep", str(other), "--out", str(out), "--resume"]) == 2
    err = capsys.readouterr().err.strip()
    assert "holds a different sweep (the spec differs at sweep.seeds: 2 there, 3 now)" in err
    assert err.count("\n") == 0


def test_sweep_report_tables_match_the_runs(tmp_path, client):
    out = run_sweep(load_sweep_spec(spec_dict()), tmp_path / "s", client=client,
                    progress=False, report=False)
    path = sweep_report(out, metric="ed_rmse")
    df = load_runs(out)
    text = path.read_text()
    med = np.median(df.loc[df["plant.m11"] == 3.0, "ed_rmse"])
    assert f"| 3 | 8 | {med:.4g} |" in text
    assert (out / "figures" / "heatmap-ed_rmse-plant-m11-plant-d22.png").is_file()


# --- real processes: scheduler, workers and client on loopback ----------------------

def _spawn(args, log):
    return subprocess.Popen([sys.executable, "-m", *args], stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)


def _stop(procs):
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    for p in procs:
        p.wait(timeout=10)


@pytest.fixture
def cluster(tmp_path):
    """A ``dask scheduler`` and two ``dask worker`` processes (no nanny: a killed worker
    stays dead); yields (address, [scheduler, worker, worker])."""
    sched_file = tmp_path / "scheduler.json"
    log = open(tmp_path / "cluster.log", "w")  # noqa: SIM115
    procs = [_spawn(["distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0",
                     "--dashboard-address", ":0", "--scheduler-file", str(sched_file)], log)]
    try:
        t0 = time.time()
        while not sched_file.is_file() and time.time() - t0 < 20:
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        for _ in range(2):
            procs.append(_spawn(["distributed.cli.dask_worker", address, "--nthreads", "1",
                                 "--no-nanny", "--no-dashboard"], log))
        from distributed import Client
        with Client(address, timeout="20s") as c:
            c.wait_for_workers(2, timeout=30)
        yield address, procs
    finally:
        _stop(procs)
        log.close()


def _chunks(out):
    return len(list((out / "runs").glob("chunk-*.parquet")))


def _heavier(**kw):
    # About 4 s of runs on one core: time to kill something in the middle.
    return spec_dict(set=["simulation.duration=30", "simulation.steady_window=10"], seeds=25,
                     chunk=40, vary={"plant.m11": [2.0, 3.0, 4.0, 5.0, 6.0],
                                     "plant.d22": {"low": 4.0, "high": 12.0, "num": 4}}, **kw)


@pytest.mark.timeout(90)
def test_killed_worker_chunk_is_rerun_and_every_run_is_present_once(tmp_path, cluster):
    address, procs = cluster
    spec = load_sweep_spec(_heavier())
    out = tmp_path / "s"
    import threading
    done = {}
    th = threading.Thread(target=lambda: done.setdefault("out", run_sweep(
        spec, out, scheduler=address, progress=False, report=False)))
    th.start()
    t0 = time.time()
    while _chunks(out) < 3 and time.time() - t0 < 40:
        time.sleep(0.02) if (out / "runs").is_dir() else time.sleep(0.05)
    procs[1].send_signal(signal.SIGKILL)  # a worker, mid-chunk
    killed_at = _chunks(out)
    th.join(timeout=60)
    assert "out" in done and killed_at < plan_sweep(spec).n_chunks
    assert procs[1].poll() is not None and procs[2].poll() is None
    assert_same_rows(load_runs(out), plan_sweep(spec))


@pytest.mark.timeout(90)
def test_client_killed_mid_sweep_resumes_to_the_uninterrupted_result(tmp_path, cluster):
    address, _ = cluster
    spec = write_spec(tmp_path / "s.toml", **_heavier()["sweep"])
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "bsrtrack", "sweep", str(spec), "--out", str(out),
           "--scheduler", address, "--no-report", "--no-progress"]
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.time()
    while (not (out / "runs").is_dir() or _chunks(out) < 3) and time.time() - t0 < 40:
        time.sleep(0.02)
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=10)
    n_before = _chunks(out)
    n_chunks = plan_sweep(load_sweep_spec(spec)).n_chunks
    assert 0 < n_before < n_chunks
    r = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert f"{n_before} already done" in r.stderr
    full = run_sweep(load_sweep_spec(spec), tmp_path / "full", scheduler=address,
                     progress=False, report=False)
    pd.testing.assert_frame_equal(load_runs(out), load_runs(full), check_exact=True)
    assert _chunks(out) == n_chunks and not list((out / "runs").glob(".*"))


def test_dataset_reads_with_plain_pandas(tmp_path, client):
    out = run_sweep(load_sweep_spec(spec_dict()), tmp_path / "s", client=client,
                    progress=False, report=False)
    df = pd.read_parquet(Path(out) / "runs")
    assert len(df) == 16 and df["run"].is_unique


def test_readme_and_example_specs_load():
    import re
    import tomllib
    root = Path(__file__).resolve().parents[1]
    example = plan_sweep(load_sweep_spec(root / "docs/examples/sweep-current-mass.toml"))
    assert (example.n_points, example.n_runs) == (42, 840)
    text = (root / "docs" / "sweeps-and-tuning.md").read_text()
    block = re.search(r"```toml\n(\[sweep\].*?)```", text, re.S).group(1)
    readme = plan_sweep(load_sweep_spec(tomllib.loads(block)))
    for k in example.values:
        np.testing.assert_array_equal(readme.values[k], example.values[k])
    from bsrtrack.experiments.tune import load_tune_config
    cfg = load_tune_config(root / "docs/examples/tune-los.toml")
    assert len(cfg.params) == 7 and cfg.scenarios == ("paper-straight-los", "paper-circle-los")
