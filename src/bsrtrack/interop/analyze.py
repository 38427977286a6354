"""``bsrtrack analyze``: frequency-domain analysis of a scenario's ADRC loops.

For each channel (X, Y, yaw) the loop of `ladrc_channel` with the real
plant's input gain and damping, the zero-order hold and the measurement
delay; its gain, phase and delay margins and closed-loop bandwidth; Bode
and Nyquist figures; the same table over every shipped preset; and, for a
channel whose loop is unstable, why in numbers.
"""

import math

import numpy as np

from ..controller import ADRCConfig
from ..io import atomic_savefig, atomic_write_json, atomic_write_text, provenance, results_dir
from .ladrc import channel_margins, ladrc_channel, loop_response, scenario_channels

__all__ = ["analyze_scenario", "analyze", "explain_unstable", "CHANNELS"]

CHANNELS = ("x", "y", "yaw")


def analyze_scenario(scenario, delay=None):
    """``{channel: (LADRCChannel, margins)}`` for a scenario's ADRC."""
    chans = scenario_channels(scenario, delay=delay)
    return {c: (ch, channel_margins(ch)) for c, ch in chans.items()}


def explain_unstable(ch, m):
    """A few sentences, in numbers, on why an unstable channel is unstable."""
    nominal = channel_margins(ladrc_channel(ch.gains, ch.period, None, damping=ch.damping,
                                            eso=ch.eso, td=ch.td, delay=ch.delay))
    ratio = ch.b_true / ch.b0
    rho = m["spectral_radius"]
    grow = math.log(2.0) / (math.log(rho) / ch.period) if rho > 1 else math.inf
    lines = [f"b0 = {ch.b0:.4g} against a true input gain b = {ch.b_true:.4g}: b/b0 = "
             f"{ratio:.4g} ({20 * math.log10(abs(ratio)):.1f} dB)."]
    if nominal["stable"]:
        lines.append(
            f"With b = b0 the same gains are stable for plant gains from "
            f"{nominal['gm_lower']:.3g} b0 to {nominal['gm_upper']:.3g} b0 "
            f"({nominal['gm_lower_db']:.1f} dB to +{nominal['gm_upper_db']:.1f} dB; phase margin "
            f"{nominal['pm']:.1f} deg at {nominal['wgc']:.2f} rad/s).")
        if ratio < nominal["gm_lower"]:
            side = "lies below the lower gain margin"
        elif ratio > nominal["gm_upper"]:
            side = "lies above the upper gain margin"
        else:
            side = "lies between the gain margins of one crossing but not of all"
        lines.append(f"b/b0 = {ratio:.4g} {side}, so the closed loop has a pole "
                     f"at |z| = {rho:.5f}: the error grows {100 * (rho - 1):.2f}% per "
                     f"{1000 * ch.period:.0f} ms period and doubles every {grow:.2f} s.")
    else:
        lines.append(f"The gains are unstable even with b = b0 (spectral radius "
                     f"{nominal['spectral_radius']:.5f}).")
    return " ".join(lines)


def _fmt(v, spec=".2f", unit=""):
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if isinstance(v, float) and math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return f"{v:{spec}}{unit}"


def _row(name, c, m):
    st = "stable" if m["stable"] else "**unstable**"
    dm = _fmt(m["delay_margin"] * 1000, ".0f") if m["stable"] else "-"
    return (f"| {name} | {c} | {m['b0_over_b']:.3g} | {st} | {m['spectral_radius']:.5f} | "
            f"{_fmt(m['gm_upper_db'], '.1f')} | {_fmt(m['gm_lower_db'], '.1f')} | "
            f"{_fmt(m['pm'], '.1f')} | {_fmt(m['wgc'], '.2f')} | {dm} | "
            f"{_fmt(m['bandwidth'], '.2f')} |")


_HEADER = ("| scenario | channel | b0/b | closed loop | spectral radius | GM up [dB] | "
           "GM down [dB] | PM [deg] | crossover [rad/s] | delay margin [ms] | bandwidth [rad/s] |\n"
           "|---|---|---|---|---|---|---|---|---|---|---|")


def _plt():
    import matplotlib
    if matplotlib.get_backend().lower() not in ("agg", "module://matplotlib_inline.backend_inline"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_bode(result, title):
    """Bode plot of the three loops ``L(e^{jwh})``; returns the figure."""
    plt = _plt()
    fig, (am, ap) = plt.subplots(2, 1, figsize=(6.4, 5.2), sharex=True)
    fig.subplots_adjust(left=0.13, right=0.97, top=0.92, bottom=0.1, hspace=0.1)
    for c, color in zip(CHANNELS, ("C0", "C1", "C3"), strict=True):
        ch, m = result[c]
        nyq = math.pi / ch.period
        w = np.geomspace(1e-2, nyq * 0.999, 1500)
        L = loop_response(ch, w)
        am.semilogx(w, 20 * np.log10(np.abs(L)), color=color, lw=1.1, ls="--" if c == "y" else "-",
                    label=f"{c}: PM {_fmt(m['pm'], '.0f')} deg, GM "
                          f"+{_fmt(m['gm_upper_db'], '.1f')}/{_fmt(m['gm_lower_db'], '.1f')} dB")
        phase = np.rad2deg(np.unwrap(np.angle(L)))
        phase -= 360.0 * math.ceil(phase[0] / 360.0)  # start in (-360, 0]: -180 is critical
        ls = "--" if c == "y" else "-"
        ap.semilogx(w, phase, color=color, lw=1.1, ls=ls)
        if math.isfinite(m["wgc"]):
            am.plot(m["wgc"], 0.0, "o", color=color, ms=4)
    am.axhline(0, color="k", lw=0.5)
    ap.axhline(-180, color="k", lw=0.5)
    for ax in (am, ap):
        ax.axvline(nyq, color="0.5", lw=0.6, ls="--")
        ax.grid(True, which="both", lw=0.3)
    am.set_ylabel("|L| [dB]")
    ap.set_ylabel("phase of L [deg]")
    ap.set_xlabel("frequency [rad/s] (dashed: Nyquist)")
    am.set_ylim(-60, 80)
    am.legend(loc="lower left", fontsize=7)
    am.set_title(title, fontsize=10)
    return fig


def plot_nyquist(result, title):
    """Nyquist plot of the three loops near the critical point -1; returns the figure."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.4, 5.0))
    fig.subplots_adjust(left=0.13, right=0.97, top=0.92, bottom=0.1)
    t = np.linspace(0, 2 * math.pi, 200)
    ax.plot(np.cos(t), np.sin(t), color="0.6", lw=0.6, ls="--")
    for c, color in zip(CHANNELS, ("C0", "C1", "C3"), strict=True):
        ch, m = result[c]
        w = np.geomspace(1e-2, math.pi / ch.period * 0.999, 3000)
        L = loop_response(ch, w)
        state = "stable" if m["stable"] else "unstable"
        ax.plot(L.real, L.imag, color=color, lw=1.1, ls="--" if c == "y" else "-",
                label=f"{c} ({state})")
        ax.plot(L.real, -L.imag, color=color, lw=0.6, ls=":")
    ax.plot([-1], [0], "k+", ms=10, mew=1.5)
    ax.set_xlim(-3, 1.5)
    ax.set_ylim(-2.5, 2.5)
    ax.set_aspect("equal")
    ax.grid(True, lw=0.3)
    ax.set_xlabel("Re L")
    ax.set_ylabel("Im L")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title, fontsize=10)
    return fig


def analyze(scenario, out=None, *, overwrite=False, delay=None, figures=True, progress=print):
    """Write ``analysis.md``, ``analysis.json``, ``provenance.json`` and the Bode and Nyquist
    figures into ``out`` (default ``bsrtrack-results/analyze-NAME/<timestamp>``).

    Returns the per-channel margins of ``scenario``.
    """
    from ..scenario import list_scenarios, load_scenario
    result = analyze_scenario(scenario, delay)
    name = scenario.name
    d = next(iter(result.values()))[0].delay
    lines = [f"# Loop analysis: {name}", "",
             f"Each ADRC channel linearised (PD law, linear ESO `{scenario.controller.eso}`, "
             f"TD in its linear zone, no saturation) at {scenario.simulation.control_rate:g} Hz, "
             f"around its plant b / (s (s + a)) with the true gain and damping of eq. (4) "
             f"(X, Y: b = 1/m11, a = d11/m11, robot heading along the axis; yaw: b = 1/m33, "
             f"a = d33/m33), a zero-order hold and {d} period(s) of measurement delay. "
             "The loop is broken at the plant input. GM up/down: the factor the plant gain "
             "may grow or shrink by before the loop turns unstable.", "",
             _HEADER]
    for c, (_ch, m) in result.items():
        lines.append(_row(name, c, m))
    for c, (ch, m) in result.items():
        if not m["stable"]:
            lines += ["", f"**Why the {c} channel is unstable.** {explain_unstable(ch, m)}"]
    lines += ["", "## Every shipped preset", "", _HEADER]
    table = {}
    for preset in list_scenarios():
        sc = load_scenario(preset)
        if not isinstance(sc.controller, ADRCConfig):
            continue  # the table covers the ADRC-family presets (tuned PID/SMC ship too)
        res = analyze_scenario(sc, delay)
        table[preset] = {c: dict(m) for c, (_, m) in res.items()}
        lines += [_row(preset, c, m) for c, (_, m) in res.items()]
    stable = all(m["stable"] for _, m in result.values())
    with results_dir(out, label=f"analyze-{name}", overwrite=overwrite) as staging:
        if figures:
            for kind, fn in (("bode", plot_bode), ("nyquist", plot_nyquist)):
                fig = fn(result, f"{name}: loop L(z) per channel")
                atomic_savefig(fig, staging / f"{name}-{kind}.png", dpi=110)
                _plt().close(fig)
            lines += ["", f"![Bode]({name}-bode.png)", f"![Nyquist]({name}-nyquist.png)"]
        atomic_write_text(staging / "analysis.md", "\n".join(lines) + "\n")
        atomic_write_json(staging / "analysis.json", {
            "scenario": name, "delay_periods": d,
            "channels": {c: dict(m) for c, (_, m) in result.items()},
            "explanations": {c: explain_unstable(ch, m) for c, (ch, m) in result.items()
                             if not m["stable"]},
            "presets": table})
        atomic_write_json(staging / "provenance.json",
                          provenance("analyze", "stable" if stable else "unstable",
                                     scenario=name))
    if progress:
        progress(_HEADER)
        for c, (_, m) in result.items():
            progress(_row(name, c, m))
        for c, (ch, m) in result.items():
            if not m["stable"]:
                progress(f"{c}: {explain_unstable(ch, m)}")
    return {c: m for c, (_, m) in result.items()}
