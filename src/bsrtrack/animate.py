"""``bsrtrack animate``: a GIF of the robot, its heading and its four thrusts."""

from pathlib import Path

import numpy as np

from .errors import BsrtrackError
from .simulation import simulate

__all__ = ["animate"]

# Where each propeller sits in the drawing (body frame, forward x, left y) and
# which way it pushes (eq. 5: f2, f3 push forward, f1, f4 backward; f1, f2 on
# the right, f3, f4 on the left).  The real arm a = 27.5 mm is drawn wider.
_PROP_POS = np.array([[-0.05, -0.09], [0.05, -0.09], [0.05, 0.09], [-0.05, 0.09]])
_PROP_DIR = np.array([-1.0, 1.0, 1.0, -1.0])
_RADIUS = 0.12  # [m] drawn hull


def animate(scenario, out=None, fps=10.0, speed=10.0, overwrite=False, seed=None, progress=None):
    """Simulate ``scenario`` and write an animated GIF; returns its path.

    Parameters
    ----------
    fps : float
        GIF frames per second.
    speed : float
        Simulated seconds per GIF second.
    progress : callable or True, optional
        ``progress(done, total)`` in frames; True shows a tqdm bar.
    """
    import math
    for name, value in (("--fps", fps), ("--speed", speed)):
        if not (math.isfinite(value) and 0 < value <= 1e4):
            raise BsrtrackError(f"{name} must be a number in (0, 10000], got {value}")
    from .io import DEFAULT_ROOT, folder_label
    out = Path(out or f"{DEFAULT_ROOT}/{folder_label(scenario.name)}.gif")
    if out.exists() and not overwrite:
        raise BsrtrackError(f"{out} exists; pass --overwrite or choose another --out")
    if progress:
        from ._progress import compile_notice
        compile_notice()
    period = scenario.simulation.period
    every = max(int(round(speed / fps / period)), 1)
    res = simulate(scenario, seed=seed)  # every period: a smooth trail
    frames = range(0, len(res["t"]), every)

    from matplotlib.animation import FuncAnimation, PillowWriter
    from matplotlib.patches import Circle

    from .plots import _plt
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    fig.subplots_adjust(left=0.12, right=0.97, top=0.93, bottom=0.1)
    x, y, psi = res["x"], res["y"], res["psi"]
    forces = np.column_stack([res[f"f{i}_act"] for i in range(1, 5)])
    fmax = scenario.thrusters.f_max
    ax.plot(res["xr"], res["yr"], "b--", lw=0.8, label="reference")
    trail, = ax.plot([], [], "r-", lw=1.0, label="robot")
    ref_dot, = ax.plot([], [], "bo", ms=4)
    hull = Circle((x[0], y[0]), _RADIUS, fc="0.85", ec="k", lw=1.0)
    ax.add_patch(hull)
    heading, = ax.plot([], [], "k-", lw=1.5)
    quivers = ax.quiver(np.zeros(4), np.zeros(4), np.zeros(4), np.zeros(4), color="tab:orange",
                        angles="xy", scale_units="xy", scale=1.0, width=0.006)
    pad = 0.4
    ax.set_xlim(min(x.min(), res["xr"].min()) - pad, max(x.max(), res["xr"].max()) + pad)
    ax.set_ylim(min(y.min(), res["yr"].min()) - pad, max(y.max(), res["yr"].max()) + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, lw=0.3)
    ax.legend(loc="upper right", fontsize=8)
    title = ax.set_title("")

    def frame(i):
        c, s = np.cos(psi[i]), np.sin(psi[i])
        rot = np.array([[c, -s], [s, c]])
        pos = _PROP_POS @ rot.T + [x[i], y[i]]
        # Arrow along the push direction, length proportional to the force.
        push = (_PROP_DIR * forces[i] / fmax * 0.25)[:, None] * rot[:, 0]
        quivers.set_offsets(pos)
        quivers.set_UVC(push[:, 0], push[:, 1])
        hull.center = (x[i], y[i])
        heading.set_data([x[i], x[i] + 1.6 * _RADIUS * c], [y[i], y[i] + 1.6 * _RADIUS * s])
        trail.set_data(x[:i + 1], y[:i + 1])
        ref_dot.set_data([res["xr"][i]], [res["yr"][i]])
        title.set_text(f"{scenario.name}  t = {res['t'][i]:5.1f} s  e_d = {res['e_d'][i]:.3f} m")
        return trail, ref_dot, hull, heading, quivers, title

    anim = FuncAnimation(fig, frame, frames=frames, blit=False)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp.gif")
    from ._progress import callback
    try:
        with callback(progress, len(frames), f"{out.name}", unit="frame") as report:
            anim.save(tmp, writer=PillowWriter(fps=fps),
                      progress_callback=(lambda i, n: report(i + 1, n)) if report else None)
        tmp.replace(out)
    finally:
        tmp.unlink(missing_ok=True)
        plt.close(fig)
    return out
