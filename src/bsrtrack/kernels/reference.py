"""Reference table layout: one row per control instant, built by ``bsrtrack.trajectories``.

Columns: position ``xr, yr`` [m], velocity ``vxr, vyr`` [m/s], acceleration
``axr, ayr`` [m/s^2], path heading ``psir = atan2(vyr, vxr)`` [rad] and its
rate ``rr`` [rad/s].
"""

XR, YR, VXR, VYR, AXR, AYR, PSIR, RR = range(8)
N_REF = 8
