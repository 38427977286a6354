"""Shared checks for the parameter dataclasses' ``__post_init__``.

Every message starts with ``ClassName.field``; `bsrtrack.scenario` rewrites
that prefix into the key path of the file (``plant.m11``,
``disturbance.current.velocity``), so a TOML file, a ``--set`` override and
a `simulate_batch` override that carry the same value get the same message.
"""

import math

import numpy as np

from .errors import ConfigError


def _number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def show(value, limit=80):
    """``repr(value)`` on one line, at most about ``limit`` characters (for messages)."""
    text = " ".join(repr(value).split())
    return text if len(text) <= limit else text[:limit - 3] + "..."


def fail(obj, name, text, value):
    """Raise ConfigError ``"ClassName.name <text>, got <value>"``."""
    raise ConfigError(f"{type(obj).__name__}.{name} {text}, got {show(value)}")


def positive(obj, *names):
    """Raise ConfigError unless each named field is a finite number > 0."""
    for name in names:
        value = getattr(obj, name)
        if not (_number(value) and math.isfinite(value) and value > 0):
            fail(obj, name, "must be a finite number > 0", value)


def nonnegative(obj, *names):
    """Raise ConfigError unless each named field is a finite number >= 0."""
    for name in names:
        value = getattr(obj, name)
        if not (_number(value) and math.isfinite(value) and value >= 0):
            fail(obj, name, "must be a finite number >= 0", value)


def finite(obj, *names):
    """Raise ConfigError unless each named field (number or sequence) is finite."""
    for name in names:
        value = getattr(obj, name)
        items = value if isinstance(value, tuple) else (value,)
        if not all(_number(v) and math.isfinite(v) for v in items):
            fail(obj, name, "must be finite numbers", value)


def integer(obj, name, lo, hi):
    """Raise ConfigError unless the field is an integer in ``[lo, hi]``."""
    value = getattr(obj, name)
    if not (isinstance(value, int) and not isinstance(value, bool) and lo <= value <= hi):
        fail(obj, name, f"must be an integer from {lo} to {hi}", value)


def length(obj, name, n, what):
    """Raise ConfigError unless the tuple field has ``n`` entries (``what`` names them)."""
    value = getattr(obj, name)
    if len(value) != n:
        fail(obj, name, f"must be {what}", value)


def choice(obj, name, options):
    """Raise ConfigError unless the field is one of ``options``."""
    value = getattr(obj, name)
    if value not in options:
        fail(obj, name, f"must be one of {', '.join(map(repr, options))}", value)


# --- arguments of the public functions over the kernels ----------------------

def vector(value, n, name, what):
    """``value`` as a finite float64 array of shape ``(n,)``, or InputError.

    The kernels index their arrays without bounds checks: a shorter array
    would be read past its end, so the shape is checked here, first.
    """
    from .errors import InputError
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{name} must be {n} numbers {what}, got {show(value)}") from None
    if arr.shape != (n,):
        raise InputError(f"{name} must be {n} numbers {what}, got shape {arr.shape}: "
                         f"{show(value)}")
    if not np.isfinite(arr).all():
        raise InputError(f"{name} must be finite, got {show(value)}")
    return arr


def scalar(value, name, finite_only=True):
    """``value`` as a float (finite unless ``finite_only`` is False), or InputError."""
    from .errors import InputError
    if isinstance(value, bool):
        raise InputError(f"{name} must be a number, got {show(value)}")
    try:
        out = float(value)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{name} must be a number, got {show(value)}") from None
    if math.isnan(out) or (finite_only and not math.isfinite(out)):
        raise InputError(f"{name} must be {'finite' if finite_only else 'a number, not NaN'}, "
                         f"got {show(value)}")
    return out
