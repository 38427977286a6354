"""Numba-compiled kernels: every equation of the paper, written once.

The kernels are pure functions on floats and flat ``float64`` arrays.  The
Python API (``bsrtrack.model``, ``bsrtrack.thrusters``, ``bsrtrack.adrc``,
``bsrtrack.controller``), the single-run simulator, the batch engine and a
hardware loop all call these same compiled functions.

Each flat vector is described once, by a field table (``layout.Layout``)
in the module of the kernel that reads it: ``model.PLANT``,
``thrust.THRUSTERS``, ``actuators.PROPELLERS``, ``camera.CAMERA``,
``environment.DISTURBANCE``, ``reference.REFERENCE``, the controller
parameters and state of each type (``tracking.ADRC_PARAMS`` /
``ADRC_STATE``, ``pid.PID_PARAMS`` / ``PID_STATE``, ``smc.SMC_PARAMS`` /
``SMC_STATE``, ``nmpc.NMPC_PARAMS`` / ``NMPC_STATE``), ``outputs.OUTPUTS`` and ``outputs.DIAGNOSTICS`` (what every
controller step writes), ``loop.SIM``, ``loop.TRACE``, ``loop.WORK``,
``metrics.METRICS``.  The index constants are looked up in the table by
name, the Python side packs by name, and blocks a kernel loops over are
checked at import (``layout.LayoutError``).

Following a parameter from the TOML key to the kernel line is one lookup by
its name.  ``controller.yaw.wo`` is the field ``wo`` of the yaw
``ChannelGains`` (``bsrtrack.controller``), packed as ``"yaw_wo"`` into
``tracking.ADRC_PARAMS``, whose offset is ``CH_YAW + AC_WO``: search
``AC_WO`` in ``tracking.py`` (``adrc_configure``: the ESO gains of each
channel).  Likewise ``plant.d22`` is ``model.D22``, ``thrusters.a`` is
``thrust.A_ARM``, ``simulation.diverge_distance`` is ``loop.SP_DIV_DIST``.

Compiled code is cached on disk.  Numba keys a cached function on its own
source file only, not on the kernels it inlines from other files, so the
cache folder is keyed here on a hash of all kernel sources: editing any
kernel starts a fresh cache instead of reusing stale code.  A folder set
with ``NUMBA_CACHE_DIR`` is used as it is.
"""

import hashlib
import os
from pathlib import Path


def _configure_cache():
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    from numba import config
    here = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for src in sorted(here.glob("*.py")):
        digest.update(src.name.encode())
        digest.update(src.read_bytes())
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "bsrtrack"
    folder = base / f"numba-{digest.hexdigest()[:16]}"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return  # numba falls back to its default locations
    config.CACHE_DIR = str(folder)


_configure_cache()
