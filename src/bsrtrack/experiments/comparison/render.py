"""The comparison's report and figures: COMPARISON.md, ECDFs and trace plots.

Everything here reads the summary (`bsrtrack.experiments.comparison.runner`)
or arrays of it; nothing runs a simulation.
"""

import math

import numpy as np

from ...io import atomic_savefig

__all__ = ["report", "ecdf", "trace_plots"]


def _fmt(v):
    return "n/a" if v != v else (f"{1e3 * v:.1f}" if v < 10 else f"{v:.0f} m")


def _draws_line(s):
    """How many draws each controller ran per cell."""
    fewer = [f"{n} for {c}" for c, n in s["controller_draws"].items() if n != s["draws"]]
    return f"{s['draws']} draws (seed {s['draw_seed']}) per cell" + \
        (f" ({', '.join(fewer)})" if fewer else "")


def _durations_line(s):
    """The run length, and the missions' where it differs."""
    text = f"{s['duration_s']:g} s runs"
    if s.get("missions") and s["mission_duration_s"] != s["duration_s"]:
        text += f" ({s['mission_duration_s']:g} s for missions)"
    return text


def report(s):
    """COMPARISON.md: one table per set, e_d distribution per controller and condition."""
    conditions = s["conditions"]
    lines = [f"# {s['title']}", "",
             f"{_draws_line(s)}; {_durations_line(s)}, "
             f"e_d is the mean over the final {s['window_s']:g} s; lost: status not "
             f"tracking (e_d > {s['lost_threshold_m']} m at any instant of the final window, or "
             f"diverged). Whole run: settle time (e_d within 5 cm for 10 s, from the start "
             f"pose), p95 and max of e_d after settling, integral of e_d. "
             f"Generated in {s['elapsed_s']:.0f} s of wall time (per controller: \"Cost of the "
             f"runs\").", ""]
    pooled = s.get("pooled", {})
    sets = [("held-out", "Held-out paths"), ("missions", "Held-out missions"),
            ("design", "Design paths")]
    for set_name, title in sets:
        keys = sorted({k.split("|")[1] for k in pooled if k.startswith(set_name + "|")})
        if not keys:
            continue
        lines += [f"## {title} pooled: final window median / p99 / max [mm], lost; whole run",
                  "", "| controller | " + " | ".join(conditions) + " |",
                  "|---|" + "---|" * len(conditions)]
        for c in keys:
            row, whole = [], []
            for cond in conditions:
                v = pooled.get(f"{set_name}|{c}|{cond}")
                row.append("" if v is None else f"{_fmt(v['median'])} / {_fmt(v['p99'])} / "
                           f"{_fmt(v['max'])}, {100 * v['lost']:.1f}% (n={v['n']})")
                whole.append("" if v is None else _whole_cell(v))
            lines.append(f"| {c} | " + " | ".join(row) + " |")
            lines.append(f"| {c}, whole run | " + " | ".join(whole) + " |")
        lines += ["", "Whole-run rows: median settle time [s] (p95; never settled), median of the "
                  "p95 and of the largest e_d after settling [mm].", ""]
    lines += _render_feasibility(s.get("feasibility", {}))
    lines += _versus(s, "adrc-plus", "nmpc")
    for set_name, names in (("Held-out paths", s["held_out"]),
                            ("Held-out missions", s.get("missions", [])),
                            ("Design paths", s["design"])):
        if not names:
            continue
        lines += [f"## {set_name}", "",
                  "| path | condition | controller | n | median [mm] | p95 [mm] | p99 [mm] | "
                  "max [mm] | lost | diverged | settle median / p95 [s], never | p95 after "
                  "settle, median [mm] | integral of e_d, median [m s] |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for key, v in s["cells"].items():
            c, p, k = key.split("|")
            if p not in names:
                continue
            lines.append(f"| {p} | {k} | {c} | {v['n']} | {_fmt(v['median'])} | {_fmt(v['p95'])} "
                         f"| {_fmt(v['p99'])} | {_fmt(v['max'])} | {100 * v['lost']:.1f}% | "
                         f"{100 * v['diverged']:.1f}% | {_sec(v.get('settle_median'))} / "
                         f"{_sec(v.get('settle_p95'))}, {_pct(v.get('never_settled', np.nan))} | "
                         f"{_fmt(v.get('p95_settled_median', np.nan))} | "
                         f"{v.get('iae_median', np.nan):.2f} |")
        lines.append("")
    lines += _render_split(s.get("current_split", {}), s["current_speed_ms"])
    if s.get("cost"):
        lines += ["## Cost of the runs", "",
                  f"| controller | runs | wall time [s] | per {s['duration_s']:g} s run [ms] | "
                  "failed solves |",
                  "|---|---|---|---|---|"]
        for c, v in s["cost"].items():
            lines.append(f"| {c} | {v['runs']} | {v['seconds']:.0f} | "
                         f"{1e3 * v['seconds'] / max(v['runs'], 1):.1f} | "
                         f"{v['failed_solves'] if c in s['counts_failed_solves'] else '-'} |")
        lines.append("")
    if s["nmpc_solve"]:
        lines += ["## NMPC solves", "", "| cell | p50 [ms] | p95 [ms] | max [ms] | failed solves |",
                  "|---|---|---|---|---|"]
        for key, v in s["nmpc_solve"].items():
            lines.append(f"| {key} | {v['p50_ms']:.1f} | {v['p95_ms']:.1f} | {v['max_ms']:.1f} | "
                         f"{v['failures']} of {v['solves']} |")
    return "\n".join(lines) + "\n"


def _pct(v):
    return "n/a" if v != v else f"{100 * v:.1f}%"


def _sec(v):
    return "n/a" if v is None or v != v else ("never" if v == np.inf else f"{v:.1f}")


def _whole_cell(v):
    """A pooled cell's whole-run figures: settle median (p95; never), p95 / max after."""
    if "settle_median" not in v:
        return ""
    return (f"{_sec(v['settle_median'])} s ({_sec(v['settle_p95'])}; "
            f"{_pct(v['never_settled'])}), {_fmt(v['p95_settled_median'])} / "
            f"{_fmt(v['max_settled_median'])}")


def _render_feasibility(feas):
    """Lines of the missions' feasibility labels and what shaping did."""
    if not feas:
        return []
    rows = [f"| {p} | {'feasible' if v['feasible'] else 'infeasible'} | "
            f"{', '.join(v['shaping']['steps']) or '-'} | {v['shaping']['time_added_s']:.1f} | "
            f"{1e3 * v['shaping']['max_deviation_m']:.1f} | "
            f"{'yes' if v['shaping']['feasible'] else 'no'} | {v['message'] or '-'} |"
            for p, v in feas.items()]
    return ["## Missions: feasibility and shaping", "",
            "Every controller is given the same shaped reference (`bsrtrack.shaping`, on by "
            "default).", "",
            "| mission | as planned | shaping | time added [s] | max deviation [mm] | "
            "feasible after | why |", "|---|---|---|---|---|---|---|", *rows, ""]


def _render_split(split, speed):
    """Lines of the current cells split by whether the current leaves the path feasible."""
    if not split:
        return []
    rows = [f"| {k.split('|')[1]} | {k.split('|')[0]} | {v['n']} | {_pct(v['infeasible'])} | "
            f"{_pct(v['lost_feasible'])} | {_fmt(v['max_feasible'])} | "
            f"{_pct(v['lost_infeasible'])} |"
            for k, v in sorted(split.items(), key=lambda kv: kv[0].split("|")[::-1])]
    return ["## Where the current makes the path infeasible", "",
            f"In a {100 * speed:g} cm/s current a robot pointing along its course must "
            "point along the path's course through the water; where the path's velocity nearly "
            "cancels the current that course turns faster than the yaw limits allow, and "
            "`check_feasible` with the draw's current, over the whole run (starts and stops "
            "included), labels the draw infeasible. A label, not a verdict: such a draw can "
            "still be tracked, late or by planning ahead. Lost runs split by it:", "",
            "| path | controller | n | draws infeasible | lost, feasible draws | "
            "max e_d, feasible draws [mm] | lost, infeasible draws |",
            "|---|---|---|---|---|---|---|", *rows, ""]


def _versus(s, a, b):
    """Lines of the table of controller ``a`` against ``b`` on every held-out and design
    cell both ran: medians, their ratio, p99, max and fraction lost."""
    cells = s["cells"]
    rows = []

    def ratio(x, y):
        return f"{x / y:.2f}" if y > 0 and math.isfinite(x) and math.isfinite(y) else "n/a"
    for set_name in ("held_out", "missions", "design"):
        for p in s.get(set_name, []):
            for cond in s["conditions"]:
                va, vb = cells.get(f"{a}|{p}|{cond}"), cells.get(f"{b}|{p}|{cond}")
                if va is None or vb is None:
                    continue
                sa, sb = va.get("settle_median", np.nan), vb.get("settle_median", np.nan)
                qa, qb = (va.get("p95_settled_median", np.nan),
                          vb.get("p95_settled_median", np.nan))
                rows.append(f"| {set_name.replace('_', '-')} | {p} | {cond} | {_fmt(va['median'])} "
                            f"({va['n']}) | {_fmt(vb['median'])} ({vb['n']}) | "
                            f"{ratio(va['median'], vb['median'])} | "
                            f"{_fmt(va['p99'])} / {_fmt(va['max'])}, {100 * va['lost']:.1f}% | "
                            f"{_fmt(vb['p99'])} / {_fmt(vb['max'])}, {100 * vb['lost']:.1f}% | "
                            f"{_sec(sa)} / {_sec(sb)} ({ratio(sa, sb)}) | "
                            f"{_fmt(qa)} / {_fmt(qb)} ({ratio(qa, qb)}) |")
    if not rows:
        return []
    return [f"## {a} against {b}: medians [mm] (n), ratio, p99 / max [mm] and lost; settle "
            "time and p95 after settling (medians, ratio)", "",
            f"| set | path | condition | {a} median | {b} median | {a} / {b} | {a} p99 / max, "
            f"lost | {b} p99 / max, lost | settle [s] {a} / {b} | p95 after settle [mm] "
            f"{a} / {b} |", "|---|---|---|---|---|---|---|---|---|---|", *rows, ""]


def ecdf(out, results, s):
    """ECDFs per controller, one panel per condition, per path set: of the
    final-window e_d (``ecdf-<set>.png``) and of the settle time
    (``ecdf-settle-<set>.png``; a draw that never settled is off the right
    edge, so its curve ends below 1)."""
    from ...plots import _plt
    plt = _plt()
    lost = s["lost_threshold_m"]
    last = max(s["durations_s"].values())
    # One panel per condition that runs on every path.
    panels = [c for c in s["conditions"] if c not in s["condition_paths"]]
    for set_name, names in (("held-out", s["held_out"]), ("missions", s["missions"]),
                            ("design", s["design"])):
        if not names or not panels:
            continue

        def final(cell):
            ed = np.asarray(cell[0], dtype=float)
            return np.maximum(np.where(np.isfinite(ed), ed, 1e3), 1e-5)

        def settle(cell):
            st = np.asarray(cell[2]["settle_time"], dtype=float)
            return np.where(np.isfinite(st), st, 1e9)

        def log_axis(ax):
            ax.axvline(lost, color="k", lw=0.6, ls="--")
            ax.set_xscale("log")
            ax.set_xlim(1e-4, 10)

        _ecdf_figure(plt, out / f"ecdf-{set_name}.png", results, names, panels, final,
                     "final-window e_d [m]", log_axis, "upper left",
                     f"{set_name} paths: ECDF over draws (all paths of the set pooled)")
        _ecdf_figure(plt, out / f"ecdf-settle-{set_name}.png", results, names, panels, settle,
                     "settle time [s] (5 cm for 10 s)",
                     lambda ax: ax.set_xlim(0, last), "lower right",
                     f"{set_name}: ECDF of the settle time over draws (paths pooled)")


def _ecdf_figure(plt, dest, results, names, panels, values, xlabel, axis, legend, title):
    """One ECDF figure: per condition of ``panels`` a panel, per controller the ECDF of
    ``values(cell)`` pooled over the paths ``names``."""
    fig, axs = plt.subplots(1, len(panels), figsize=(4 * len(panels), 3.8), sharey=True,
                            squeeze=False)
    axs = axs[0]
    fig.subplots_adjust(left=0.05, right=0.99, top=0.86, bottom=0.14, wspace=0.08)
    for ax, cond in zip(axs, panels, strict=True):
        for c in sorted({k[0] for k in results}):
            vals = [values(results[(c, p, cond)]) for p in names if (c, p, cond) in results]
            if not vals:
                continue
            v = np.sort(np.concatenate(vals))
            ax.step(v, np.arange(1, len(v) + 1) / len(v), where="post",
                    label=f"{c} ({len(v)})", lw=1.0)
        axis(ax)
        ax.set_title(cond)
        ax.set_xlabel(xlabel)
        ax.grid(True, lw=0.3)
    axs[0].set_ylabel("fraction of draws")
    axs[0].legend(fontsize=7, loc=legend)
    fig.suptitle(title)
    atomic_savefig(fig, dest, dpi=80)
    plt.close(fig)


#: NMPC ingredients, one changed at a time from the default (label, options).


def trace_plots(out, traces, draws, fmt="png", dpi=120):
    """Per path and condition, ``plots/PATH-CONDITION.FMT``: the path of draw 0, e_d(t)
    (mean, band = min..max over the draws) and propeller 1's force of draw 0, one
    line style per controller.  ``traces``: ``{(controller, path, condition): (draws,
    rows, [t, x, y, xr, yr, e_d, f1, f2, f3, f4])}``."""
    from ...plots import REFERENCE, _plt, line_style
    plt = _plt()
    pdir = out / "plots"
    pdir.mkdir(exist_ok=True)
    ctrls = list(dict.fromkeys(k[0] for k in traces))
    styles = {c: line_style(i) for i, c in enumerate(ctrls)}  # the same in every plot
    for tname, kname in dict.fromkeys(k[1:] for k in traces):
        keys = [(c, tname, kname) for c in ctrls if (c, tname, kname) in traces]
        fig, axs = plt.subplots(1, 3, figsize=(15, 4.6), layout="constrained")
        for key in keys:
            tr = traces[key]
            st = styles[key[0]]
            t = tr[0, :, 0]
            axs[0].plot(tr[0, :, 1], tr[0, :, 2], lw=0.9, label=key[0], **st)
            ed = tr[:, :, 5]
            axs[1].plot(t, ed.mean(axis=0), lw=0.9, label=key[0], **st)
            axs[1].fill_between(t, ed.min(axis=0), ed.max(axis=0), color=st["color"],
                                alpha=0.15, lw=0)
            axs[2].plot(t, tr[0, :, 6], lw=0.7, label=key[0], **st)
        ref = traces[keys[0]][0]
        axs[0].plot(ref[:, 3], ref[:, 4], lw=0.8, label="reference", **REFERENCE)
        axs[0].set_aspect("equal", adjustable="datalim")
        axs[0].set_title("path (draw 0)")
        axs[0].set_xlabel("x [m]")
        axs[0].set_ylabel("y [m]")
        axs[1].set_yscale("log")
        axs[1].set_title(f"e_d: mean, band = min..max over {draws} draws")
        axs[1].set_xlabel("t [s]")
        axs[1].set_ylabel("e_d [m]")
        axs[2].set_title("propeller 1 force (draw 0)")
        axs[2].set_xlabel("t [s]")
        axs[2].set_ylabel("f1 [N]")
        for a in axs:
            a.grid(True, lw=0.3)
            a.legend(fontsize=7, loc="upper right")
        fig.suptitle(f"{tname}, {kname}")
        atomic_savefig(fig, pdir / f"{tname}-{kname}.{fmt}", dpi=dpi)
        plt.close(fig)
