"""Numba-compiled kernels: every equation of the paper, written once.

The kernels are pure functions on floats and flat ``float64`` arrays.  The
Python API (``bsrtrack.model``, ``bsrtrack.thrusters``, ``bsrtrack.adrc``,
``bsrtrack.controller``), the single-run simulator, the batch engine and a
hardware loop all call these same compiled functions.
"""
