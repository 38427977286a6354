"""Small numeric helpers shared by all kernels: angle wrapping, sign, RNG."""

import math

import numpy as np
from numba import njit

TWO_PI = 2.0 * math.pi

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_INV_2_53 = 1.0 / 9007199254740992.0


@njit(cache=True, error_model="numpy")
def sign(x):
    """Signum with sign(0) = 0."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return 0.0


@njit(cache=True, error_model="numpy")
def wrap_angle(angle):
    """Wrap an angle to [-pi, pi) [rad] (to rounding).

    ``floor`` rather than float ``%``: the same result to an ulp, and five
    times cheaper in the 50 Hz loop, which wraps five angles a step.
    """
    return angle - TWO_PI * math.floor((angle + math.pi) / TWO_PI)


@njit(cache=True, error_model="numpy")
def _mix64(z):
    z = (z ^ (z >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    return z ^ (z >> _S31)


@njit(cache=True, error_model="numpy")
def stream_key(seed):
    """Scramble an integer seed into a 64-bit stream key."""
    return _mix64(np.uint64(seed) * _GOLDEN + _GOLDEN)


@njit(cache=True, error_model="numpy")
def uniform01(key, counter):
    """Counter-based uniform draw in [0, 1) (SplitMix64 finaliser).

    Draw ``counter`` of stream ``key`` depends on nothing else, so a run
    gives the same numbers whatever the batch size, thread count or order
    of evaluation.
    """
    # Cast: a key that passed through Python arrives as int64, and int64 +
    # uint64 would be computed in float64.
    z = np.uint64(key) + (np.uint64(counter) + np.uint64(1)) * _GOLDEN
    return float(_mix64(z) >> _S11) * _INV_2_53


@njit(cache=True, error_model="numpy")
def normal01(key, counter):
    """Counter-based standard normal draw (Box-Muller on draws 2c and 2c+1)."""
    u1 = uniform01(key, 2 * counter)
    u2 = uniform01(key, 2 * counter + 1)
    return math.sqrt(-2.0 * math.log(1.0 - u1)) * math.cos(TWO_PI * u2)


#: Salts that give each random process of a run its own stream.
SALT_DISTURBANCE = 0
SALT_CAMERA = 0x5EED_CA11
SALT_CURRENT = 0xC0FF_EE00
