"""Shared checks for the parameter dataclasses' ``__post_init__``."""

import math

from .errors import ConfigError


def positive(obj, *names):
    """Raise ConfigError unless each named field is a finite number > 0."""
    for name in names:
        value = getattr(obj, name)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ConfigError(
                f"{type(obj).__name__}.{name} must be a finite number > 0, got {value!r}")


def nonnegative(obj, *names):
    """Raise ConfigError unless each named field is a finite number >= 0."""
    for name in names:
        value = getattr(obj, name)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
            raise ConfigError(
                f"{type(obj).__name__}.{name} must be a finite number >= 0, got {value!r}")


def finite(obj, *names):
    """Raise ConfigError unless each named field (number or sequence) is finite."""
    for name in names:
        value = getattr(obj, name)
        items = value if isinstance(value, tuple) else (value,)
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in items):
            raise ConfigError(
                f"{type(obj).__name__}.{name} must be finite numbers, got {value!r}")


def choice(obj, name, options):
    """Raise ConfigError unless the field is one of ``options``."""
    value = getattr(obj, name)
    if value not in options:
        raise ConfigError(
            f"{type(obj).__name__}.{name} must be one of {', '.join(map(repr, options))}, "
            f"got {value!r}")
