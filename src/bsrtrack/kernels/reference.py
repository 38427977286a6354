"""Reference table layout: one row per control instant, built by ``bsrtrack.trajectories``.

Columns: position ``xr, yr`` [m], velocity ``vxr, vyr`` [m/s], acceleration
``axr, ayr`` [m/s^2], path heading ``psir = atan2(vyr, vxr)`` [rad] and its
rate ``rr`` [rad/s].
"""

from .layout import Layout

REFERENCE = Layout("reference row", "xr yr vxr vyr axr ayr psir rr")
XR, YR, VXR, VYR, AXR, AYR, PSIR, RR = REFERENCE.at("xr yr vxr vyr axr ayr psir rr")
N_REF = REFERENCE.size
