"""Numba-compiled kernels: every equation of the paper, written once.

The kernels are pure functions on floats and flat ``float64`` arrays.  The
Python API (``bsrtrack.model``, ``bsrtrack.thrusters``, ``bsrtrack.adrc``,
``bsrtrack.controller``), the single-run simulator, the batch engine and a
hardware loop all call these same compiled functions.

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
