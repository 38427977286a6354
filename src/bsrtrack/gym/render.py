"""``render_mode="rgb_array"`` of `bsrtrack.gym.TrackEnv`: the scene as an RGB image.

Drawn with matplotlib's Agg backend (no display needed): the reference path
(grey), the robot's track so far (blue), the robot as a circle with a line
along its heading, the reference point now (orange cross) and the four
propeller thrusts as arrows along the body's surge axis.  Each propeller sits
on the side its yaw moment implies (eq. 5: propeller ``i`` pushes along
``s_u[i] = (-1, +1, +1, -1)`` and turns the robot with ``s_r[i] = (-1, +1, -1,
+1) a``, so it is at lateral offset ``-s_r[i] / s_u[i]`` times the arm); the
arrow's length is its force over ``f_max`` times the robot's drawn radius.
"""

import numpy as np

from ..kernels.reference import XR, YR

__all__ = ["Renderer", "SIZE"]

SIZE = 400  # [px] side of the square image
#: Surge direction and side of each propeller (eq. 5), in units of the drawn radius.
_SURGE = np.array([-1.0, 1.0, 1.0, -1.0])
_SIDE = -np.array([-1.0, 1.0, -1.0, 1.0]) / _SURGE
_FRONT = np.array([-0.45, 0.45, 0.45, -0.45])  # where along the body each is drawn
_RADIUS = 0.15  # [m] drawn radius of the robot (display only)


class Renderer:
    """One figure kept for the environment's life; `draw` returns its pixels."""

    def __init__(self, setup):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        self._s = setup
        self._f_max = float(setup.scenario.thrusters.f_max)
        self.fig = Figure(figsize=(SIZE / 100, SIZE / 100), dpi=100)
        self.canvas = FigureCanvasAgg(self.fig)
        ax = self.fig.add_axes([0.16, 0.11, 0.8, 0.84])
        self.ax = ax
        ref = setup.ref[:setup.scenario.simulation.n_steps + 1]
        ax.plot(ref[:, XR], ref[:, YR], color="0.6", lw=1.5)
        self._box = (ref[:, XR].min(), ref[:, XR].max(), ref[:, YR].min(), ref[:, YR].max())
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        self._track, = ax.plot([], [], color="#0072B2", lw=2.0)
        self._body, = ax.plot([], [], color="k", lw=1.5)
        self._heading, = ax.plot([], [], color="k", lw=1.5)
        self._target, = ax.plot([], [], "x", color="#E69F00", ms=8, mew=2)
        self._arrows = [ax.plot([], [], color="#D55E00", lw=2)[0] for _ in range(4)]
        self._time = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top")
        self._xy = []
        self._state = np.zeros(6)
        self._forces = np.zeros(4)

    def start(self, state, forces):
        """A new episode from true state ``state`` with propeller forces ``forces`` [N]."""
        self._xy = [state[:2].copy()]
        self._state, self._forces = state.copy(), np.array(forces, dtype=float)

    def record(self, state, forces):
        """The state and forces after a step."""
        self._xy.append(state[:2].copy())
        self._state, self._forces = state.copy(), np.array(forces, dtype=float)

    def draw(self, k):
        """The image at control period ``k``: uint8 array (SIZE, SIZE, 3)."""
        x, y, psi = self._state[:3]
        c, s = np.cos(psi), np.sin(psi)
        track = np.array(self._xy) if self._xy else np.zeros((0, 2))
        self._track.set_data(track[:, 0], track[:, 1])
        ang = np.linspace(0, 2 * np.pi, 40)
        self._body.set_data(x + _RADIUS * np.cos(ang), y + _RADIUS * np.sin(ang))
        self._heading.set_data([x, x + 1.6 * _RADIUS * c], [y, y + 1.6 * _RADIUS * s])
        k = int(min(k, len(self._s.ref) - 1))
        self._target.set_data([self._s.ref[k, XR]], [self._s.ref[k, YR]])
        for i, line in enumerate(self._arrows):
            bx, by = _FRONT[i] * _RADIUS, _SIDE[i] * 0.6 * _RADIUS  # body frame
            length = _SURGE[i] * _RADIUS * self._forces[i] / self._f_max
            px, py = x + c * bx - s * by, y + s * bx + c * by
            line.set_data([px, px + c * length], [py, py + s * length])
        self._time.set_text(f"t = {k * self._s.scenario.simulation.period:.2f} s")
        # The path's box, grown to keep the robot in view, made square.
        x0, x1, y0, y1 = self._box
        x0, x1, y0, y1 = min(x0, x), max(x1, x), min(y0, y), max(y1, y)
        half = max(x1 - x0, y1 - y0) / 2 + 0.5
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        self.ax.set_xlim(cx - half, cx + half)
        self.ax.set_ylim(cy - half, cy + half)
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[:, :, :3].copy()

    def close(self):
        self.fig.clear()
