"""The one place where degrees are converted (config and plot edges only)."""

import math

DEG = math.pi / 180.0  #: radians per degree


def to_radians(value, unit):
    """Convert ``value`` given per ``unit`` ("rad" or "deg") of angle to per radian.

    A quantity *per degree* (e.g. deg/s^2) becomes ``value * DEG`` per
    radian.
    """
    return value * DEG if unit == "deg" else value
