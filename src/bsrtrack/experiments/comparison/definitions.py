"""What the comparisons compare: the catalogue of paths, the controllers, the draws.

The catalogue's paths, by set:

- ``DESIGN``: what anything was designed or tuned on: the paper's straight
  line and circle, a tighter circle, and a figure-eight and a sinusoid;
- ``HELD_OUT``: figure-eights of other sizes, sinusoids of other amplitudes
  and wavelengths, splines through random waypoints (the headline set);
- ``MISSIONS``: a lawnmower survey with line-arc U-turns, a rounded square
  (90 degree turns), a waypoint route with line-arc corners and station
  keeping after a 2 m approach (held out too), each labelled feasible or
  not (`bsrtrack.trajectories.check_feasible`) and shaped as every run
  shapes an infeasible path (`bsrtrack.shaping`, the same for every
  controller).

A spec (`bsrtrack.experiments.comparison.spec`) names catalogue paths by
name or gives its own.  `draws` gives the per-draw plant factors, pose
offsets and current directions; `controllers` the compared configurations
(the ``tuned-*`` presets of the equal-budget search, or the hand-set values).
"""

import math
from pathlib import Path

import numpy as np

from ...controller import ADRCConfig, ADRCPlusConfig, ChannelGains
from ...trajectories import (
    Circle,
    FigureEight,
    Lawnmower,
    RoundedPolygon,
    Route,
    Sinusoid,
    StationKeeping,
    Straight,
    Waypoints,
)

#: Whole-run metrics kept per draw (see `bsrtrack.kernels.metrics`).
WHOLE_RUN = ("settle_time", "ed_p95_settled", "ed_max_settled", "iae", "off_path_fraction")
#: The plant parameters a ``plant`` draw multiplies by its factors.
PLANT_FIELDS = ("m11", "m22", "m33", "d11", "d22", "d33")
DRAW_SEED = 12345  # the protocol's draws; tuning draws its own runs (experiments.equal_budget)


def _random_waypoints(seed, n=5, step=1.5):
    """Waypoints of a random walk with turns of at most 60 degrees (a smooth spline)."""
    rng = np.random.default_rng(seed)
    pts, heading = [np.zeros(2)], rng.uniform(-math.pi, math.pi)
    for _ in range(n - 1):
        heading += rng.uniform(-math.pi / 3, math.pi / 3)
        pts.append(pts[-1] + step * np.array([math.cos(heading), math.sin(heading)]))
    return tuple(map(tuple, np.round(pts, 3).tolist()))


#: The paper's paths and what the controllers were designed and tuned on.
DESIGN = {
    "straight": Straight(),
    "circle": Circle(radius=1.0, omega=0.1),
    "circle-0.5": Circle(radius=0.5, omega=0.2),
    "figure-eight-1.5": FigureEight(size=1.5, omega=0.05),
    "sinusoid-0.3": Sinusoid(amplitude=0.3, wavelength=4.0, speed=0.1),
}
#: Smooth paths nobody tuned on: the headline set.
HELD_OUT = {
    "figure-eight-1.0": FigureEight(size=1.0, omega=0.05),
    "figure-eight-2.5": FigureEight(size=2.5, omega=0.04),
    "sinusoid-0.5": Sinusoid(amplitude=0.5, wavelength=6.0, speed=0.1),
    "sinusoid-0.2-fast": Sinusoid(amplitude=0.2, wavelength=5.0, speed=0.12),
    "spline-a": Waypoints(points=_random_waypoints(101), speed=0.1, accel=0.01),
    "spline-b": Waypoints(points=_random_waypoints(202), speed=0.08, accel=0.01),
}
#: Missions nobody tuned on (held out): line-arc corners, surveys, holds.
MISSIONS = {
    "lawnmower": Lawnmower(origin=(0.0, 0.0), width=4.0, height=2.0, spacing=1.0,
                           turn_radius=0.4, speed=0.1, accel=0.01),
    "rounded-square": RoundedPolygon(vertices=((0.0, 0.0), (3.0, 0.0), (3.0, 3.0), (0.0, 3.0)),
                                     radius=(0.5,), laps=1, speed=0.1, accel=0.01),
    "waypoint-route": Route(points=((0.0, 0.0), (3.0, 0.0), (4.5, 2.0), (2.0, 3.5), (0.0, 2.5)),
                            radius=(0.6, 0.5, 0.6), speed=0.1, accel=0.01),
    "station-keeping": StationKeeping(points=((-2.0, 0.0), (0.0, 0.0)), dwell=(0.0, 240.0),
                                      speed=0.1, accel=0.01),
}
#: Every catalogue path by name, and its set.
CATALOGUE = {**DESIGN, **HELD_OUT, **MISSIONS}
SET_OF = {**dict.fromkeys(DESIGN, "design"), **dict.fromkeys(HELD_OUT, "held-out"),
          **dict.fromkeys(MISSIONS, "missions")}


def controllers(tuned=True, nmpc=False, presets=None):
    """The compared controllers (name -> config).

    ``tuned``: the ``tuned-<name>`` presets of the equal-budget search
    (`bsrtrack.experiments.equal_budget`) where they ship, or where ``presets``
    (a folder of ``tuned-<name>.toml``) has them; else the hand-set values
    (the paper's framework in its LOS reading, ADRC+, the baselines' and the
    NMPC's defaults).  ``nmpc``: include the NMPC.
    """
    from ...baselines import PIDConfig, SMCConfig
    yaw = ChannelGains(r0=3.490658503988659, h0=0.5, kp=0.09, kd=0.6, wo=1.2, b0=0.25)
    xy = ChannelGains(b0=0.24)
    out = {
        "adrc": ADRCConfig(x=xy, y=xy, yaw=yaw, yaw_reference="los", los_gain=0.15),
        "adrc-plus": ADRCPlusConfig(),
        "pid": PIDConfig(),
        "smc": SMCConfig(),
    }
    if nmpc:
        from ...nmpc import NMPCConfig
        out["nmpc"] = NMPCConfig()
    if tuned:
        from ...scenario import list_scenarios, load_scenario
        names = set(list_scenarios())
        for name in out:
            local = Path(presets) / f"tuned-{name}.toml" if presets else None
            if local is not None and local.is_file():
                out[name] = load_scenario(str(local)).controller
            elif f"tuned-{name}" in names:
                out[name] = load_scenario(f"tuned-{name}").controller
    return out


def draws(n, seed=DRAW_SEED, lo=0.5, hi=1.5):
    """Per-draw plant factors, pose offsets and current directions.

    Each quantity has its own random stream (children of ``seed``), drawn
    draw by draw, so the first ``m`` draws of ``draws(n)`` are ``draws(m)``.
    """
    rng = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(5)]
    return {
        "factors": rng[0].uniform(lo, hi, (n, len(PLANT_FIELDS))),
        "offset": rng[1].uniform(0.0, 1.0, n),  # [m]
        "bearing": rng[2].uniform(-math.pi, math.pi, n),
        "heading": rng[3].uniform(-math.pi, math.pi, n),  # relative to the path heading
        "current_dir": rng[4].uniform(-math.pi, math.pi, n),
    }
