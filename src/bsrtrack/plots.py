"""Figures of a simulation (the paper's Figs. 6-9 and more). Needs matplotlib."""

import numpy as np

from .io import atomic_savefig

__all__ = ["plot_trajectory", "plot_errors", "plot_surge", "plot_yaw", "plot_forces",
           "save_figures", "FIGURES"]


def _plt():
    import matplotlib
    if matplotlib.get_backend().lower() not in ("agg", "module://matplotlib_inline.backend_inline"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


class _Thin:
    """A result's signals thinned to at most ``n`` points (a 90 dpi figure shows no more)."""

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
    # Fixed margins: a layout engine would double the cost of every savefig.
    fig, axs = plt.subplots(nrows, 1, figsize=figsize, sharex=nrows > 1)
    fig.subplots_adjust(left=0.13, right=0.97, top=0.92, bottom=0.12, hspace=0.12)
    return fig, axs


def plot_trajectory(res, ax=None):
    """Robot path against the reference in the world frame (Figs. 6, 8)."""
    res = _Thin(res)
    fig, ax = _axes(ax, figsize=(5.5, 5.0))
    ax.plot(res["xr"], res["yr"], "b-", lw=1.2, label="reference")
    ax.plot(res["x"], res["y"], "r-", lw=1.0, label="robot")
    ax.plot(res["x"][:1], res["y"][:1], "ro", ms=4)
    ax.plot(res["xr"][:1], res["yr"][:1], "bo", ms=4)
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
    axs[0].plot(t, res["e_d"], "k-", lw=0.9)
    axs[0].set_ylabel("e_d [m]")
    axs[0].axhline(res.metrics["ed_ss"], color="r", lw=0.7, ls="--",
                   label=f"final 30 s mean {res.metrics['ed_ss']:.4f} m")
    axs[0].legend(loc="upper right")
    axs[1].plot(t, res["e_theta"], "k-", lw=0.7)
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
    ax.plot(res["t"], res["u"], "r-", lw=0.9, label="u")
    ax.plot(res["t"], np.hypot(res["vxr"], res["vyr"]), "b--", lw=0.9, label="|v_ref|")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("speed [m/s]")
    ax.grid(True, lw=0.3)
    ax.legend(loc="upper right")
    ax.set_title(f"{res.scenario.name}: surge speed")
    return ax


def plot_yaw(res, ax=None):
    """Heading and yaw rate, with the yaw reference and path heading."""
    res = _Thin(res)
    fig, axs = _axes(ax, nrows=2, figsize=(6.5, 4.5))
    t = res["t"]
    # psi is continuous (the plant state); unwrap the references to match.
    axs[0].plot(t, res["psi"], "r-", lw=0.9, label="psi")
    axs[0].plot(t, np.unwrap(res["psi_d"]), "g-", lw=0.6, label="yaw reference")
    axs[0].plot(t, np.unwrap(res["psi_r"]), "b--", lw=0.8, label="path heading")
    axs[0].set_ylabel("angle [rad]")
    axs[0].legend(loc="upper right", fontsize=8)
    axs[1].plot(t, res["r"], "k-", lw=0.8)
    axs[1].set_ylabel("r [rad/s]")
    axs[1].set_xlabel("t [s]")
    for a in axs:
        a.grid(True, lw=0.3)
    axs[0].set_title(f"{res.scenario.name}: yaw and yaw rate")
    return axs


def plot_forces(res, ax=None):
    """The four propeller forces and the allocator's bounds."""
    res = _Thin(res)
    fig, ax = _axes(ax, figsize=(6.5, 3.5))
    for i in range(1, 5):
        ax.plot(res["t"], res[f"f{i}"], lw=0.6, label=f"f{i}")
    thr = res.scenario.thrusters
    for f in (thr.f_min, thr.f_max):
        ax.axhline(f, color="k", lw=0.6, ls=":")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("force [N]")
    ax.grid(True, lw=0.3)
    ax.legend(loc="upper right", ncol=4, fontsize=8)
    ax.set_title(f"{res.scenario.name}: propeller forces "
                 f"(saturated {100 * res.metrics['saturated_fraction']:.1f}% of steps)")
    return ax


#: File stem -> plotting function, in the order of the paper's figures.
FIGURES = {"trajectory": plot_trajectory, "errors": plot_errors, "surge": plot_surge,
           "yaw": plot_yaw, "forces": plot_forces}


def save_figures(res, out_dir, dpi=90):
    """Write every figure of ``FIGURES`` as ``out_dir/STEM.png``; returns the paths."""
    plt = _plt()
    paths = []
    for stem, fn in FIGURES.items():
        axes = fn(res)
        fig = np.atleast_1d(axes)[0].figure
        path = f"{out_dir}/{stem}.png"
        atomic_savefig(fig, path, dpi=dpi)
        plt.close(fig)
        paths.append(path)
    return paths
