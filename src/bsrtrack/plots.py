"""Figures of a simulation (the paper's Figs. 6-9 and more). Needs matplotlib.

Colours are the Okabe-Ito palette (distinguishable with every common form of
colour blindness), and each propeller and each controller also has its own
line style, so the figures read in grey print too.  Headings are drawn
wrapped to (-pi, pi] (``unwrap_heading=True`` draws them continuous).
"""

import math

import numpy as np

from .io import atomic_savefig

__all__ = ["plot_trajectory", "plot_errors", "plot_surge", "plot_yaw", "plot_forces",
           "save_figures", "FIGURES", "FORMATS", "PALETTE", "line_style", "wrap_pi"]

#: Okabe & Ito (2008) colour-blind-safe palette, black first.
PALETTE = ("#000000", "#D55E00", "#0072B2", "#009E73", "#CC79A7", "#E69F00", "#56B4E9",
           "#F0E442")
_DASHES = ("-", "--", "-.", ":", (0, (5, 1, 1, 1, 1, 1)), (0, (1, 1)), (0, (8, 2)),
           (0, (3, 1, 3, 3)))
#: Figure file formats of `save_figures` (``--format``).
FORMATS = ("png", "pdf", "svg")
DEFAULT_DPI = 150
REFERENCE = {"color": PALETTE[0], "ls": "--"}
ROBOT = {"color": PALETTE[1], "ls": "-"}


def line_style(i):
    """Colour and line style of series ``i`` (propeller ``i + 1``, the i-th controller)."""
    return {"color": PALETTE[1 + i % (len(PALETTE) - 1)], "ls": _DASHES[i % len(_DASHES)]}


def wrap_pi(angle):
    """Wrap angles to (-pi, pi] [rad]."""
    return np.pi - np.mod(np.pi - np.asarray(angle, dtype=float), 2 * np.pi)


def _broken(angle):
    """Wrapped angles with NaN at each wrap, so a line does not cross the plot."""
    a = np.array(angle, dtype=float)
    if a.size > 1:
        a[1:][np.abs(np.diff(a)) > np.pi] = np.nan
    return a


def _fmt(value, spec, unit=""):
    return "n/a" if value is None or (isinstance(value, float) and math.isnan(value)) \
        else f"{value:{spec}}{unit}"


def _plt():
    import matplotlib
    if matplotlib.get_backend().lower() not in ("agg", "module://matplotlib_inline.backend_inline"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


class _Thin:
    """A result's signals thinned to at most ``n`` points (a figure shows no more)."""

    def __init__(self, res, n=2000):
        self._res = res
        self._step = max(1, len(res["t"]) // n)
        self.scenario = res.scenario
        self.metrics = res.metrics

    def __getitem__(self, name):
        return self._res[name][::self._step]


def _axes(ax, nrows=1, figsize=(6.0, 4.0)):
    if ax is not None:
        return ax.figure, ax
    plt = _plt()
    # The constrained layout engine sizes the margins to the labels: nothing clipped.
    fig, axs = plt.subplots(nrows, 1, figsize=figsize, sharex=nrows > 1, layout="constrained")
    return fig, axs


def plot_trajectory(res, ax=None):
    """Robot path against the reference in the world frame (Figs. 6, 8)."""
    res = _Thin(res)
    fig, ax = _axes(ax, figsize=(5.5, 5.0))
    ax.plot(res["xr"], res["yr"], lw=1.2, label="reference", **REFERENCE)
    ax.plot(res["x"], res["y"], lw=1.0, label="robot", **ROBOT)
    ax.plot(res["x"][:1], res["y"][:1], "o", ms=4, color=ROBOT["color"])
    ax.plot(res["xr"][:1], res["yr"][:1], "o", ms=4, color=REFERENCE["color"])
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, lw=0.3)
    ax.legend(loc="upper right")
    ax.set_title(res.scenario.name)
    return ax


def plot_errors(res, ax=None):
    """Distance error e_d and heading error e_theta (Figs. 7, 9)."""
    res = _Thin(res)
    fig, axs = _axes(ax, nrows=2, figsize=(6.5, 4.5))
    t = res["t"]
    axs[0].plot(t, res["e_d"], lw=0.9, **REFERENCE | {"ls": "-"})
    axs[0].set_ylabel("e_d [m]")
    ed_ss = res.metrics.get("ed_ss")
    if ed_ss is not None:
        axs[0].axhline(ed_ss, color=PALETTE[1], lw=0.8, ls="--",
                       label=f"final-window mean {_fmt(ed_ss, '.4f', ' m')}")
        axs[0].legend(loc="upper right")
    axs[1].plot(t, res["e_theta"], lw=0.7, color=PALETTE[0])
    axs[1].set_ylabel("e_theta [rad]")
    axs[1].set_xlabel("t [s]")
    for a in axs:
        a.grid(True, lw=0.3)
    axs[0].set_title(f"{res.scenario.name}: tracking errors")
    return axs


def plot_surge(res, ax=None):
    """Surge speed u against the reference speed."""
    res = _Thin(res)
    fig, ax = _axes(ax, figsize=(6.5, 3.0))
    ax.plot(res["t"], res["u"], lw=0.9, label="u", **ROBOT)
    ax.plot(res["t"], np.hypot(res["vxr"], res["vyr"]), lw=0.9, label="|v_ref|", **REFERENCE)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("speed [m/s]")
    ax.grid(True, lw=0.3)
    ax.legend(loc="upper right")
    ax.set_title(f"{res.scenario.name}: surge speed")
    return ax


def plot_yaw(res, ax=None, unwrap_heading=False):
    """Heading (wrapped to (-pi, pi], or continuous), heading error and yaw rate."""
    res = _Thin(res)
    fig, axs = _axes(ax, nrows=3, figsize=(6.5, 6.0))
    t = res["t"]
    if unwrap_heading:
        # psi is continuous (the plant state); unwrap the references to match.
        angles = {"psi": res["psi"], "yaw reference": np.unwrap(res["psi_d"]),
                  "path heading": np.unwrap(res["psi_r"])}
    else:
        angles = {"psi": _broken(wrap_pi(res["psi"])),
                  "yaw reference": _broken(wrap_pi(res["psi_d"])),
                  "path heading": _broken(wrap_pi(res["psi_r"]))}
    styles = (ROBOT, line_style(2) | {"ls": "-."}, REFERENCE)
    widths = (0.9, 0.7, 0.8)
    for (label, a), st, lw in zip(angles.items(), styles, widths, strict=True):
        axs[0].plot(t, a, lw=lw, label=label, **st)
    axs[0].set_ylabel("heading [rad]")
    if not unwrap_heading:
        axs[0].set_ylim(-math.pi * 1.05, math.pi * 1.05)
        axs[0].set_yticks([-math.pi, -math.pi / 2, 0, math.pi / 2, math.pi],
                          ["-pi", "-pi/2", "0", "pi/2", "pi"])
    axs[0].legend(loc="upper right", fontsize=8)
    axs[1].plot(t, wrap_pi(res["e_theta"]), lw=0.8, color=PALETTE[0])
    axs[1].set_ylabel("e_theta [rad]")
    axs[2].plot(t, res["r"], lw=0.8, color=PALETTE[0])
    axs[2].set_ylabel("r [rad/s]")
    axs[2].set_xlabel("t [s]")
    for a in axs:
        a.grid(True, lw=0.3)
    axs[0].set_title(f"{res.scenario.name}: heading, heading error and yaw rate")
    return axs


def plot_forces(res, ax=None):
    """The four propeller forces and the allocator's bounds."""
    res = _Thin(res)
    fig, ax = _axes(ax, figsize=(6.5, 3.5))
    for i in range(4):
        ax.plot(res["t"], res[f"f{i + 1}"], lw=0.7, label=f"f{i + 1}", **line_style(i))
    thr = res.scenario.thrusters
    for f in (thr.f_min, thr.f_max):
        ax.axhline(f, color="0.4", lw=0.6, ls=":")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("force [N]")
    ax.grid(True, lw=0.3)
    ax.legend(loc="upper right", ncol=4, fontsize=8)
    sat = res.metrics.get("saturated_fraction")
    ax.set_title(f"{res.scenario.name}: propeller forces "
                 f"(scaled in {_fmt(None if sat is None else 100 * sat, '.1f', '%')} of steps)")
    return ax


#: File stem -> plotting function, in the order of the paper's figures.
FIGURES = {"trajectory": plot_trajectory, "errors": plot_errors, "surge": plot_surge,
           "yaw": plot_yaw, "forces": plot_forces}


def save_figures(res, out_dir, fmt="png", dpi=None, unwrap_heading=False):
    """Write every figure of ``FIGURES`` as ``out_dir/STEM.FMT``; returns the paths.

    Parameters
    ----------
    fmt : {"png", "pdf", "svg"}
    dpi : float, optional
        Resolution of PNGs (and of rasterised parts of vector files), default 150.
    unwrap_heading : bool
        Draw the heading continuous instead of wrapped to (-pi, pi].
    """
    from .errors import ConfigError
    if fmt not in FORMATS:
        raise ConfigError(f"figure format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    plt = _plt()
    paths = []
    for stem, fn in FIGURES.items():
        axes = fn(res, unwrap_heading=unwrap_heading) if fn is plot_yaw else fn(res)
        fig = np.atleast_1d(axes)[0].figure
        path = f"{out_dir}/{stem}.{fmt}"
        atomic_savefig(fig, path, dpi=dpi or DEFAULT_DPI)
        plt.close(fig)
        paths.append(path)
    return paths
