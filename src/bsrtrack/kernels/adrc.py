"""ADRC building blocks: fhan, fal, tracking differentiator, linear ESO.

References
----------
J. Han, "From PID to active disturbance rejection control", IEEE Trans.
Ind. Electron. 56(3), 2009 (fhan, fal, TD, nonlinear feedback).
Z. Gao, "Scaling and bandwidth-parameterization based controller tuning",
ACC 2003 (linear ESO, beta = (3 wo, 3 wo^2, wo^3)).
R. Miklosovic, A. Radke, Z. Gao, "Discrete implementation and
generalization of the extended state observer", ACC 2006 (ZOH current
estimator).
"""

import math

from numba import njit

from .common import sign

ESO_EULER = 0
ESO_ZOH = 1
#: Forward Euler, advanced after the law with this step's input (``tracking.adrc_step``).
ESO_TEXTBOOK = 2
LAW_PD = 0
LAW_FAL = 1


@njit(cache=True, error_model="numpy")
def fhan(x1, x2, r0, h0):
    """Han's time-optimal synthesis function (Han 2009, eq. 19), d = r0 h0^2.

    In its linear zone ``fhan = -(x1 + 2 h0 x2) / h0^2``.
    """
    d = r0 * h0 * h0
    a0 = h0 * x2
    y = x1 + a0
    a1 = math.sqrt(d * (d + 8.0 * abs(y)))
    a2 = a0 + sign(y) * (a1 - d) / 2.0
    sy = (sign(y + d) - sign(y - d)) / 2.0
    a = (a0 + y - a2) * sy + a2
    sa = (sign(a + d) - sign(a - d)) / 2.0
    return -r0 * (a / d - sign(a)) * sa - r0 * sign(a)


@njit(cache=True, error_model="numpy")
def fal(e, alpha, delta):
    """Han's power function: ``e / delta^(1-alpha)`` inside ``|e| <= delta``,
    ``|e|^alpha sign(e)`` outside."""
    if abs(e) <= delta:
        return e / delta ** (1.0 - alpha)
    return abs(e) ** alpha * sign(e)


@njit(cache=True, error_model="numpy")
def td_update(v1, v2, v, r0, h0, h, v_max):
    """One step of the discrete tracking differentiator.

    ``v1 += h v2`` and ``v2 += h fhan(v1 - v, v2, r0, h0)``, both from the
    old state; ``v2`` is then bounded to ``[-v_max, v_max]`` when
    ``v_max > 0``.  Returns ``(v1, v2)``.
    """
    f = fhan(v1 - v, v2, r0, h0)
    v1n = v1 + h * v2
    v2n = v2 + h * f
    if v_max > 0.0:
        v2n = min(max(v2n, -v_max), v_max)
    return v1n, v2n


@njit(cache=True, error_model="numpy")
def eso_gains(wo, h, method):
    """Observer gains ``(l1, l2, l3)`` of `eso_correct`.

    ``ESO_EULER`` and ``ESO_TEXTBOOK``: ``h beta`` with Gao's ``beta = (3 wo,
    3 wo^2, wo^3)``, so the update is explicit Euler of the continuous
    observer (poles at ``1 - wo h``).
    ``ESO_ZOH``: the current estimator of the ZOH-discretised model
    (Miklosovic and Gao 2006), ``(1 - b^3, 3/(2h) (1-b)^2 (1+b), (1-b)^3/h^2)``
    with ``b = exp(-wo h)``: a triple pole of the error dynamics at ``b``.
    """
    if method == ESO_ZOH:
        beta = math.exp(-wo * h)
        om = 1.0 - beta
        return 1.0 - beta * beta * beta, 1.5 / h * om * om * (1.0 + beta), om * om * om / (h * h)
    return 3.0 * wo * h, 3.0 * wo * wo * h, wo * wo * wo * h


@njit(cache=True, error_model="numpy")
def eso_correct(z1, z2, z3, y, u, b0, h, method, l1, l2, l3):
    """One ESO step with precomputed gains (see `eso_update`)."""
    if method == ESO_ZOH:
        # Predict with the ZOH model of y'' = z3 + b0 u, then correct.
        acc = z3 + b0 * u
        p1 = z1 + h * z2 + 0.5 * h * h * acc
        p2 = z2 + h * acc
        e = y - p1
        return p1 + l1 * e, p2 + l2 * e, z3 + l3 * e
    e = y - z1
    return z1 + h * z2 + l1 * e, z2 + h * (z3 + b0 * u) + l2 * e, z3 + l3 * e


@njit(cache=True, error_model="numpy")
def eso_update(z1, z2, z3, y, u, b0, wo, h, method):
    """One step of the linear (bandwidth-parameterised) ESO.

    Observes ``y'' = f + b0 u`` with ``z = (y, y', f)``, from measurement
    ``y`` and input ``u``; ``method`` is ``ESO_EULER``, ``ESO_TEXTBOOK``
    (the same forward-Euler update) or ``ESO_ZOH`` (see `eso_gains`).

    ``ESO_ZOH`` predicts over the last period with ``u`` held and corrects
    with ``y`` (a current estimator: ``y`` at step k, ``u`` the input of step
    k-1, returns the estimate at step k).  The Euler update returns
    ``z + h (A z + B u) + L (y - z1)``: fed ``y_k`` and ``u_{k-1}`` (as
    ``ESO_EULER`` is in the tracking framework) it gives the estimate used
    at step k; fed ``y_k`` and ``u_k`` after the law (``ESO_TEXTBOOK``) it
    gives the estimate for step k+1.

    Returns ``(z1, z2, z3)``.
    """
    l1, l2, l3 = eso_gains(wo, h, method)
    return eso_correct(z1, z2, z3, y, u, b0, h, method, l1, l2, l3)


@njit(cache=True, error_model="numpy")
def feedback(e1, e2, kp, kd, law, a1, a2, delta):
    """Virtual control ``u0`` from the state errors.

    ``LAW_PD``: the linear PD of eq. (13), ``kp e1 + kd e2``.
    ``LAW_FAL``: Han's nonlinear combination
    ``kp fal(e1, a1, delta) + kd fal(e2, a2, delta)``.
    """
    if law == LAW_FAL:
        return kp * fal(e1, a1, delta) + kd * fal(e2, a2, delta)
    return kp * e1 + kd * e2
