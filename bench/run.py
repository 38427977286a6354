"""bsrtrack benchmarks, side by side in one process run.

    pip install -e ".[bench]" && python bench/run.py --out BENCHMARKS.md

Measures, on this machine: (a) one paper-circle run against the plain-Python
baseline (``baseline.py``); (b) the same loop in python-control; (c) batch
throughput for 1, 100 and 10,000 runs on 1 and 2 threads; (d) peak resident
memory of 10,000 runs x 7,500 steps kept as metrics; (e) cold and warm
``bsrtrack reproduce``; (f) the controller's ``step`` from Python.  Prints a
Markdown report (and writes it with ``--out``); ratios are computed from runs
made here, now, one after the other.
"""

import argparse
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

import baseline  # noqa: E402  (this folder: Python puts a script's own folder first on the path)

import bsrtrack as bt  # noqa: E402
from bsrtrack.io import atomic_write_text  # noqa: E402

STEPS = 7500


def timed(fn, repeat):
    """Median wall time [s] of ``repeat`` calls, and the last result."""
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def machine():
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import numba
    try:
        import control
        ctv = control.__version__
    except ImportError:
        ctv = "not installed"
    return (f"{cpu}; {os.cpu_count()} logical cores; {platform.system()} {platform.release()}; "
            f"Python {platform.python_version()}, numpy {np.__version__}, numba {numba.__version__}, "
            f"python-control {ctv}, bsrtrack {bt.__version__}")


def bench_single(rows, quick):
    sc = bt.load_scenario("paper-circle")
    bt.simulate(sc)  # compile / load cache
    t_bt, res = timed(lambda: bt.simulate(sc), 20)
    t_py, states = timed(lambda: baseline.simulate(sc), 1 if quick else 3)
    dev = float(np.max(np.abs(np.array(states) - res.trace[:, 1:7])))
    rows["single"] = dict(t_bt=t_bt, t_py=t_py, dev=dev)
    try:
        import control  # noqa: F401
        import pycontrol
    except ImportError:
        rows["pycontrol"] = None
        return
    pycontrol.discrete(sc, n_steps=10)
    t_disc, s_disc = timed(lambda: pycontrol.discrete(sc), 1)
    n_cont = 200 if quick else 500
    t_cont, s_cont = timed(lambda: pycontrol.continuous(sc, n_steps=n_cont), 1)
    rows["pycontrol"] = dict(
        t_disc=t_disc, dev_disc=float(np.max(np.abs(s_disc - res.trace[:, 1:7]))),
        t_cont_per_step=t_cont / n_cont,
        dev_cont=float(np.max(np.abs(s_cont - res.trace[:n_cont, 1:7]))), n_cont=n_cont)


def bench_batch(rows, quick):
    sc = bt.load_scenario("paper-circle")
    bt.simulate_batch(sc, 2)
    out, spread = {}, {}
    for n in (1, 100, 1000 if quick else 10000):
        best = {1: 0.0, 2: 0.0}
        ratios = []
        for _ in range(3):  # interleaved, best of 3: the VM's second core is shared
            rep = {}
            for threads in (1, 2):
                t, _ = timed(lambda n=n, threads=threads: bt.simulate_batch(sc, n, threads=threads), 1)
                rep[threads] = n * STEPS / t
                best[threads] = max(best[threads], rep[threads])
            ratios.append(rep[2] / rep[1])
        out[(n, 1)], out[(n, 2)] = best[1], best[2]
        spread[n] = ratios
    rows["batch"] = out
    rows["batch_ratios"] = spread


def _child(code, env=None):
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={**os.environ, **(env or {})}, check=True)
    return proc.stdout.strip().splitlines()[-1]


def bench_memory(rows, quick):
    n = 1000 if quick else 10000
    code = (
        "import resource, bsrtrack as bt\n"
        "bt.simulate_batch('paper-circle', 2)\n"
        "base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
        f"r = bt.simulate_batch('paper-circle', {n}, keep='metrics')\n"
        "peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
        "print(base / 1024, peak / 1024)\n")
    base, peak = map(float, _child(code).split())
    rows["memory"] = dict(n=n, base=base, peak=peak)


def bench_startup(rows, quick):
    with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as out:
        env = {"NUMBA_CACHE_DIR": cache}
        res = {}
        for label, target in (("cold", "a"), ("warm", "b")):
            t = time.perf_counter()
            subprocess.run(["bsrtrack", "reproduce", "--out", f"{out}/{target}"], check=True,
                           capture_output=True, env={**os.environ, **env})
            res[label] = time.perf_counter() - t
        rows["startup"] = res


def bench_step(rows, quick):
    from bsrtrack.checks import controller_step_time
    times = [controller_step_time("paper-circle", 20000) for _ in range(3)]
    rows["step"] = dict(median=statistics.median(times), runs=times)


def report(rows, elapsed, command):
    s = rows["single"]
    lines = [
        "# bsrtrack benchmarks",
        "",
        f"Command: `{command}` ({elapsed:.0f} s). Machine: {machine()}.",
        "",
        "A closed-loop step is one 20 ms control period: the paper's three ADRCs, the "
        "allocator, RK4 plant integration with the scenario's 2 substeps, disturbance "
        "sampling, and recording or metrics. Scenario: `paper-circle`, 150 s = 7,500 steps.",
        "",
        "## (a, b) One run",
        "",
        "| implementation | time per run | steps/s | bsrtrack is faster by | max state deviation from bsrtrack |",
        "|---|---|---|---|---|",
        f"| bsrtrack `simulate` (full trace) | {s['t_bt'] * 1e3:.2f} ms | {STEPS / s['t_bt']:,.0f} | 1 | 0 |",
        f"| plain Python (`bench/baseline.py`) | {s['t_py'] * 1e3:.0f} ms | {STEPS / s['t_py']:,.0f} | "
        f"**{s['t_py'] / s['t_bt']:.0f}x** | {s['dev']:.1e} |",
    ]
    pc = rows.get("pycontrol")
    if pc:
        t_cont = pc["t_cont_per_step"] * STEPS
        lines += [
            f"| python-control, discrete-time `nlsys` + `input_output_response` | {pc['t_disc'] * 1e3:.0f} ms | "
            f"{STEPS / pc['t_disc']:,.0f} | **{pc['t_disc'] / s['t_bt']:.0f}x** | {pc['dev_disc']:.1e} |",
            f"| python-control, continuous plant `nlsys`, one `input_output_response` per period "
            f"(RK45; {pc['n_cont']} periods timed) | {t_cont * 1e3:,.0f} ms (extrapolated) | "
            f"{1 / pc['t_cont_per_step']:,.0f} | **{t_cont / s['t_bt']:.0f}x** | "
            f"{pc['dev_cont']:.1e} (first {pc['n_cont']} periods) |",
        ]
    b = rows["batch"]
    ns = sorted({n for n, _ in b})
    lines += [
        "",
        "## (c) Batch throughput (`simulate_batch`, metrics only; best of 3 interleaved runs)",
        "",
        "| runs | 1 thread [M steps/s] | 2 threads [M steps/s] | 2 threads / 1 thread "
        "| ratio in each repetition |",
        "|---|---|---|---|---|",
    ]
    for n in ns:
        reps = ", ".join(f"{r:.2f}" for r in rows["batch_ratios"][n])
        lines.append(f"| {n:,} | {b[(n, 1)] / 1e6:.2f} | {b[(n, 2)] / 1e6:.2f} | "
                     f"{b[(n, 2)] / b[(n, 1)]:.2f} | {reps} |")
    m = rows["memory"]
    st = rows["startup"]
    sp = rows["step"]
    lines += [
        "",
        "## (d) Memory, (e) start-up, (f) controller step",
        "",
        "| measurement | value | target |",
        "|---|---|---|",
        f"| peak RSS, {m['n']:,} runs x 7,500 steps, `keep=\"metrics\"` | {m['peak']:.0f} MB "
        f"(process after import and compile: {m['base']:.0f} MB) | < 500 MB |",
        f"| `bsrtrack reproduce`, cold (empty numba cache: compiles every kernel) | {st['cold']:.1f} s | <= 20 s |",
        f"| `bsrtrack reproduce`, warm (cached kernels) | {st['warm']:.1f} s | <= 5 s |",
        f"| `ADRCController.step` from Python, median of 20,000 calls (3 repeats: "
        f"{', '.join(f'{t:.1f}' for t in sp['runs'])}) | {sp['median']:.1f} us | <= 20 us |",
        "",
    ]
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", help="also write the report to this file")
    ap.add_argument("--quick", action="store_true", help="smaller sizes, for a smoke run")
    args = ap.parse_args()
    command = "python bench/run.py" + (" --quick" if args.quick else "") + (
        f" --out {args.out}" if args.out else "")
    rows = {}
    t0 = time.perf_counter()
    for name, fn in (("one run and python-control", bench_single), ("batch", bench_batch),
                     ("memory", bench_memory), ("start-up", bench_startup),
                     ("controller step", bench_step)):
        print(f"benchmark: {name}...", file=sys.stderr, flush=True)
        fn(rows, args.quick)
    text = report(rows, time.perf_counter() - t0, command)
    print(text)
    if args.out:
        atomic_write_text(args.out, text + _kept_sections(args.out))


#: Sections of the report file written by other benchmark scripts (kept on rewrite).
KEPT = ("## Closed-loop speed after the field tables", "## Sweeps on Dask",
        "## Gymnasium environments")


def _kept_sections(path):
    """The `KEPT` sections of an existing report, to append after a fresh one."""
    try:
        old = Path(path).read_text()
    except OSError:
        return ""
    parts = old.split("\n## ")
    kept = ["## " + p for p in parts[1:] if ("## " + p).startswith(KEPT)]
    return "".join("\n" + k.rstrip("\n") + "\n" for k in kept)


if __name__ == "__main__":
    main()
