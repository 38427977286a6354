"""Closed-loop speed of this tree against an earlier revision, side by side in one process.

    python bench/loop_speed.py --before 1f5fede [--out loop-speed.md]

The earlier revision's package is taken from git (``git archive``) into a
temporary folder and imported as ``bsrtrack_before``, next to ``bsrtrack``
from this tree; both compile their own kernels.  Then, interleaved (A, B,
A, B, ...) so that the load of a shared machine falls on both alike:

- one ``paper-circle`` run with its full trace (``simulate``), median of
  ``--repeat`` runs;
- a metrics-only batch (``simulate_batch``) on 1 and on 2 threads, best of
  ``--repeat``.

It also checks that both revisions give the same trace in every column
they share (bit for bit), so a speed-up is not a change of behaviour.
"""

import argparse
import importlib
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from io import BytesIO
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def import_revision(rev, folder):
    """The package ``src/bsrtrack`` of git revision ``rev``, imported as ``bsrtrack_before``."""
    blob = subprocess.run(["git", "archive", rev, "src/bsrtrack"], cwd=ROOT, check=True,
                          capture_output=True).stdout
    with tarfile.open(fileobj=BytesIO(blob)) as tar:
        tar.extractall(folder, filter="data")
    (Path(folder) / "src" / "bsrtrack").rename(Path(folder) / "bsrtrack_before")
    sys.path.insert(0, str(folder))
    return importlib.import_module("bsrtrack_before")


def timed(fn, clock=time.thread_time):
    """(wall, CPU) seconds of one call: CPU time is what a loaded machine distorts least.

    A single run counts this thread's CPU time (idle workers of an earlier
    parallel batch may spin meanwhile); a batch, which runs on worker
    threads, the whole process's.
    """
    t, c = time.perf_counter(), clock()
    fn()
    return time.perf_counter() - t, clock() - c


def kernel_call(pkg, sc, record_every):
    """``run_closed_loop`` alone on prepared vectors (no Python around it)."""
    from numpy import empty, zeros
    L = importlib.import_module(pkg.__name__ + ".kernels.loop")
    v = importlib.import_module(pkg.__name__ + ".simulation").scenario_vectors(sc, record_every)
    n_rec = sc.simulation.n_steps if record_every else 0
    rec, met = empty((n_rec, L.N_TRACE)), zeros(64)

    def call():
        L.run_closed_loop(v.x0, v.plant, v.thrusters, v.disturbance, v.camera, v.propellers,
                          v.reference, v.controller, v.sim, v.seed, rec, met)
    return call


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", required=True, help="git revision to compare against")
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--runs", type=int, default=1000, help="runs per batch")
    ap.add_argument("--out", help="also write the Markdown table here")
    args = ap.parse_args()

    import bsrtrack as after
    with tempfile.TemporaryDirectory() as tmp:
        before = import_revision(args.before, tmp)
        pkgs = {"before": before, "after": after}
        scs = {k: p.load_scenario("paper-circle") for k, p in pkgs.items()}
        steps = scs["after"].simulation.n_steps

        # Same behaviour: every shared column bit for bit.
        res = {k: pkgs[k].simulate(scs[k]) for k in pkgs}
        shared = [n for n in res["before"].names if n in res["after"].names]
        differ = [n for n in shared
                  if not np.array_equal(res["before"][n], res["after"][n], equal_nan=True)]
        for k in pkgs:  # compile the batch kernels
            pkgs[k].simulate_batch(scs[k], 4)

        single = {k: [] for k in pkgs}
        kernel = {(k, r): [] for k in pkgs for r in (1, 0)}
        calls = {(k, r): kernel_call(pkgs[k], scs[k], r) for k in pkgs for r in (1, 0)}
        batch = {(k, t): [] for k in pkgs for t in (1, 2)}
        # Per-run overrides: every run packs its own vectors in Python.
        masses = {"plant.m11": np.linspace(3.0, 5.0, args.runs)}
        varied = {k: [] for k in pkgs}
        # A controller driven from Python (check_controller's path), 1,500 steps.
        short = {k: p.load_scenario("paper-circle", ["simulation.duration=30.0"])
                 for k, p in pkgs.items()}
        python = {k: [] for k in pkgs}

        def python_run(p, sc):
            ctrl = p.ADRCController(sc.controller, sc.thrusters, sc.simulation.period)
            p.simulate(sc, controller=ctrl)
        for k, p in pkgs.items():
            python_run(p, short[k])
        for _ in range(args.repeat):
            for k, p in pkgs.items():
                single[k].append(timed(lambda p=p, k=k: p.simulate(scs[k])))
            for _ in range(5):
                for key, call in calls.items():
                    kernel[key].append(timed(call))
            for k, p in pkgs.items():
                varied[k].append(timed(lambda p=p, k=k: p.simulate_batch(
                    scs[k], args.runs, overrides=masses, threads=1), time.process_time))
                python[k].append(timed(lambda p=p, k=k: python_run(p, short[k])))
            for t in (1, 2):
                for k, p in pkgs.items():
                    batch[k, t].append(timed(
                        lambda p=p, k=k, t=t: p.simulate_batch(scs[k], args.runs, threads=t),
                        time.process_time))

    def rates(times, n_runs):
        """Steps per second of the best wall time, and per CPU second (median)."""
        wall = n_runs * steps / min(w for w, _ in times)
        cpu = n_runs * steps / statistics.median(c for _, c in times)
        return wall, cpu

    rows = [("`simulate`, one run, full trace", rates(single["before"], 1),
             rates(single["after"], 1)),
            ("`run_closed_loop` alone, full trace", rates(kernel["before", 1], 1),
             rates(kernel["after", 1], 1)),
            ("`run_closed_loop` alone, metrics only", rates(kernel["before", 0], 1),
             rates(kernel["after", 0], 1))]
    for t in (1, 2):
        rows.append((f"`simulate_batch`, {args.runs:,} runs, metrics, {t} thread{'s' * (t > 1)}",
                     rates(batch["before", t], args.runs), rates(batch["after", t], args.runs)))
    rows.append((f"`simulate_batch`, {args.runs:,} runs, per-run `plant.m11`, 1 thread",
                 rates(varied["before"], args.runs), rates(varied["after"], args.runs)))
    n_short = short["after"].simulation.n_steps / steps
    rows.append(("`simulate(controller=ADRCController(...))`, driven from Python",
                 rates(python["before"], n_short), rates(python["after"], n_short)))
    lines = [
        f"Command: `python bench/loop_speed.py --before {args.before} --repeat {args.repeat} "
        f"--runs {args.runs}`; `paper-circle`, {steps:,} steps a run; before and after "
        "interleaved in one process.  Steps per second of the best wall time of the "
        "repetitions, and in brackets per second of CPU time (median; of the calling "
        "thread for single runs, of the process for batches), which a machine loaded by "
        "other work distorts less than the wall clock.",
        "",
        f"| measurement | {args.before} [M steps/s], wall (CPU) | this tree [M steps/s], "
        "wall (CPU) | after / before, wall (CPU) |",
        "|---|---|---|---|",
    ]
    for name, (bw, bc), (aw, ac) in rows:
        lines.append(f"| {name} | {bw / 1e6:.3f} ({bc / 1e6:.3f}) | {aw / 1e6:.3f} "
                     f"({ac / 1e6:.3f}) | {aw / bw:.3f} ({ac / bc:.3f}) |")
    lines += ["", f"Trace columns shared by both: {len(shared)}; "
              f"differing: {', '.join(differ) if differ else 'none (bit for bit)'}."]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        from bsrtrack.io import atomic_write_text
        atomic_write_text(args.out, text)


if __name__ == "__main__":
    main()
