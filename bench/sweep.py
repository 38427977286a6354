"""Sweep throughput on Dask against one in-process simulate_batch of the same runs.

    pip install -e ".[sweep]" && python bench/sweep.py --out BENCHMARKS.md

Side by side in one process: a 100,000-run sweep (Sobol points over plant
mismatch x seeds) with ``run_sweep`` on a new ``LocalCluster`` of 2
single-threaded worker processes (start-up included); then, ``--repeat``
times, the same runs through one in-process ``simulate_batch`` on all cores
followed by the sweep on the already started cluster (Parquet chunks, wall
time of the call); (3) the cost of one chunk on one core and the
scheduler's cost per task (no-op tasks), from which the scaling to N machines
is estimated.  Checks that the sweep's dataset equals the in-process batch row
for row.  With ``--out`` the report replaces the "Sweeps on Dask" section of
that file (or is appended); ``bench/run.py`` keeps it when it rewrites the file.
"""

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

TITLE = "## Sweeps on Dask"


def spec_dict(points, seeds, chunk, duration):
    return {"sweep": {
        "scenario": "paper-circle-los",
        "set": [f"simulation.duration={duration}", "simulation.steady_window=20"],
        "sampler": "sobol", "points": points, "seeds": seeds, "seed": 0, "chunk": chunk,
        "vary": {"plant.m11": {"low": 2.0, "high": 6.0}, "plant.d22": {"low": 4.0, "high": 12.0},
                 "controller.yaw.kp": {"low": 0.03, "high": 0.3, "log": True}}}}


def _estimate(n, machines, cores, chunk, t_run, t_task):
    import math
    k = math.ceil(n / chunk)
    t = max(math.ceil(k / (machines * cores)) * chunk * t_run, k * t_task)
    return f"| {machines} x {cores} | {chunk} | {k} | {t:.2f} | {n / t:,.0f} |"


def _worker_cpu(client):
    return sum(client.run(time.process_time).values())


def _noop(i):
    return i


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=1000)
    ap.add_argument("--seeds", type=int, default=100)
    ap.add_argument("--chunk", type=int, default=2000)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--out", help="Markdown file whose sweep section to write")
    args = ap.parse_args()

    import numba
    import pandas as pd

    import bsrtrack as bt
    from bsrtrack.experiments.cluster import open_client
    from bsrtrack.experiments.sweep import load_sweep_spec, plan_sweep, rows_from_batch, run_sweep
    from bsrtrack.experiments.sweep_report import load_runs

    t_start = time.perf_counter()
    spec = load_sweep_spec(spec_dict(args.points, args.seeds, args.chunk, args.duration))
    plan = plan_sweep(spec)
    n = plan.n_runs
    steps = plan.scenario.simulation.n_steps
    over, seeds, _ = plan.run_overrides(0, n)
    bt.simulate_batch(plan.scenario, seeds[:4], {k: v[:4] for k, v in over.items()})  # compile

    tmp = Path(tempfile.mkdtemp(prefix="bsrtrack-sweep-bench-"))
    t_batch, t_warm, c_batch, c_warm = [], [], [], []
    try:
        print("sweep on a new LocalCluster of 2 workers ...", file=sys.stderr, flush=True)
        t = time.perf_counter()
        run_sweep(spec, tmp / "cold", workers=2, progress=False, report=False, dashboard=":0")
        t_sweep_cold = time.perf_counter() - t
        with open_client(workers=2, dashboard=":0", quiet=True) as client:
            # Warm both workers (numba cache load) before timing.
            run_sweep(load_sweep_spec(spec_dict(4, 2, 4, args.duration)), tmp / "w",
                      client=client, progress=False, report=False)
            for rep in range(args.repeat):
                print(f"repetition {rep + 1}: in-process simulate_batch of {n} runs ...",
                      file=sys.stderr, flush=True)
                t, c = time.perf_counter(), time.process_time()
                batch = bt.simulate_batch(plan.scenario, seeds, over)
                t_batch.append(time.perf_counter() - t)
                c_batch.append(time.process_time() - c)
                print(f"repetition {rep + 1}: the sweep on the started cluster ...",
                      file=sys.stderr, flush=True)
                shutil.rmtree(tmp / "warm", ignore_errors=True)
                t, c, w = time.perf_counter(), time.process_time(), _worker_cpu(client)
                run_sweep(spec, tmp / "warm", client=client, progress=False, report=False)
                t_warm.append(time.perf_counter() - t)
                # CPU seconds of the client (with the scheduler) and of the workers.
                c_warm.append(time.process_time() - c + _worker_cpu(client) - w)
            # Scheduler cost per task: many no-op tasks.
            k = 2000
            t = time.perf_counter()
            client.gather(client.map(_noop, range(k), pure=False))
            t_task = (time.perf_counter() - t) / k
        exp = pd.DataFrame({**plan.run_table(), **rows_from_batch(batch)})
        for d in ("cold", "warm"):
            pd.testing.assert_frame_equal(load_runs(tmp / d), exp, check_exact=True)
        equal = "yes, both sweeps (pandas.testing.assert_frame_equal, exact)"
        # One chunk on one core, in this process.
        lo, hi = plan.chunk_runs(0)
        o, s, _ = plan.run_overrides(lo, hi)
        t, c = time.perf_counter(), time.process_time()
        bt.simulate_batch(plan.scenario, s, o, threads=1)
        t_chunk_wall = time.perf_counter() - t
        t_chunk = time.process_time() - c  # CPU time: what a core of its own would take
        size = sum(p.stat().st_size for p in (tmp / "cold" / "runs").iterdir())
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    ratios = [b / w for b, w in zip(t_batch, t_warm, strict=True)]
    r_batch = n / min(t_batch)
    r_cold, r_warm = n / t_sweep_cold, n / min(t_warm)
    chunk = hi - lo
    n_tasks = plan.n_chunks
    import platform
    lines = [
        TITLE, "",
        f"Command: `python bench/sweep.py --out BENCHMARKS.md` ({time.perf_counter() - t_start:.0f}"
        f" s). Machine: {os.cpu_count()} logical cores, numba {numba.__version__}, "
        f"Python {platform.python_version()}; other jobs may share it, so the ratios come from "
        "runs made one after the other in this process.", "",
        f"Sweep: `paper-circle-los`, {args.duration:g} s = {steps} steps per run, Sobol points "
        f"over plant.m11, plant.d22 and controller.yaw.kp, {args.points} points x {args.seeds} "
        f"seeds = {n:,} runs in {n_tasks} chunks of {chunk}; Parquet dataset "
        f"{size / 1e6:.1f} MB. Equal to the in-process batch row for row: {equal}.", "",
        "| how | wall [s] | runs/s | M steps/s | vs in-process |", "|---|---|---|---|---|",
        f"| one in-process `simulate_batch`, {numba.get_num_threads()} numba threads (best of "
        f"{args.repeat}) | {min(t_batch):.1f} | {r_batch:,.0f} | {r_batch * steps / 1e6:.2f} | 1 |",
        f"| `run_sweep`, cluster already started (best of {args.repeat}) | {min(t_warm):.1f} | "
        f"{r_warm:,.0f} | {r_warm * steps / 1e6:.2f} | **{r_warm / r_batch:.2f}** |",
        f"| `run_sweep`, new LocalCluster of 2 workers (start-up included, once) | "
        f"{t_sweep_cold:.1f} | {r_cold:,.0f} | {r_cold * steps / 1e6:.2f} | "
        f"**{r_cold / r_batch:.2f}** |", "",
        "Each repetition ran the in-process batch and then the sweep; their ratio in each: "
        + ", ".join(f"{r:.2f}" for r in ratios) + " (in-process: "
        + ", ".join(f"{t:.1f}" for t in t_batch) + " s; sweep: "
        + ", ".join(f"{t:.1f}" for t in t_warm) + " s).", "",
        "Wall time on a machine other jobs share moves with their load; CPU time does not. "
        "CPU seconds per repetition, in-process (both threads) against the sweep (client with "
        "scheduler and Parquet writes, plus both workers): "
        + ", ".join(f"{b:.1f} / {w:.1f}" for b, w in zip(c_batch, c_warm, strict=True))
        + ": the sweep spends **" + ", ".join(f"{w / b:.2f}" for b, w in
                                              zip(c_batch, c_warm, strict=True))
        + "x** the CPU of the in-process batch (its throughput at equal CPU is the inverse, "
        + ", ".join(f"{b / w:.2f}" for b, w in zip(c_batch, c_warm, strict=True)) + ").", "",
        f"Per-chunk cost on one core: {t_chunk:.2f} s of CPU for {chunk} runs "
        f"({t_chunk / chunk * 1e3:.2f} ms per run; {t_chunk_wall:.2f} s of wall time on this "
        "shared machine). Scheduler cost per task: "
        f"{t_task * 1e3:.2f} ms (2,000 no-op tasks through the same client).", "",
        "Scaling estimate: N machines of c cores each run one chunk per core at a time "
        "and the scheduler hands out tasks one after the other, so a sweep of K chunks takes "
        f"about T(N) = max(ceil(K / (N c)) x {t_chunk:.2f} s, K x {t_task * 1e3:.2f} ms) "
        "after start-up (per-chunk Python set-up and the client's Parquet writes are inside "
        "the chunk cost measured here). The scheduler is the limit only once chunk cost / "
        f"per-task cost = {t_chunk / t_task:,.0f} cores are busy; below that, throughput "
        "grows linearly with cores as long as there are more chunks than cores:", "",
        "| machines x cores | chunk | chunks | estimated T [s] | runs/s |", "|---|---|---|---|---|",
        *[_estimate(n, m, c, ch, t_chunk / chunk, t_task) for m, c, ch in
          ((1, 2, chunk), (10, 16, chunk), (10, 16, 500), (100, 16, 500), (100, 16, 100))],
        "",
        ]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        from bsrtrack.io import atomic_write_text
        path = Path(args.out)
        old = path.read_text(encoding="utf-8") if path.is_file() else ""
        if TITLE in old:  # replace the section, up to the next one
            a, rest = old.split(TITLE, 1)
            tail = rest.split("\n## ", 1)
            new = a + text.rstrip("\n") + ("\n\n## " + tail[1] if len(tail) > 1 else "\n")
        else:
            new = old.rstrip("\n") + "\n\n" + text
        atomic_write_text(path, new)


if __name__ == "__main__":
    main()
