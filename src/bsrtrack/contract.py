"""The controller contract: what a controller configuration and a controller provide.

A scenario's ``[controller]`` is a *controller configuration*
(`ControllerConfig`): a frozen dataclass that says whether it runs in the
compiled loop and how to pack itself for the kernels, and that makes a
*controller* (`Controller`) for a robot.  Every controller the package ships
(ADRC, ADRC+, PID, SMC, the compiled NMPC) is a `CompiledController`: the
kernels' state and parameter vectors behind ``reset`` and ``step``, the same
code the simulator, the batch engine and `bsrtrack serve` run.  A controller
written in Python only needs ``reset`` and ``step``; `simulate` then drives
it period by period.

`CompiledController.seed_rates` is what a supervisor needs on recovery from
a failsafe: it starts the observers' rate states at the robot's measured
velocity, so that nothing outside the kernels writes kernel state by offset.
"""

import math
from typing import Protocol, runtime_checkable

import numpy as np
from numba import njit

from ._validate import show
from .errors import ConfigError, InputError
from .kernels import controllers as KC
from .kernels import outputs as KO
from .kernels.reference import AXR, AYR, N_REF, PSIR, RR, VXR, VYR
from .thrusters import ThrusterParams

__all__ = ["ControllerConfig", "Controller", "CompiledController", "reference_row"]


@runtime_checkable
class Controller(Protocol):
    """A controller for one robot, called once per control period.

    ``reset(pose, reference)`` initialises it from the first measured pose
    ``(x, y, psi)`` [m, m, rad] and reference (see `reference_row`);
    ``step(t, pose, reference)`` returns the four propeller forces
    ``[f1, f2, f3, f4]`` [N] (eq. 5) for the period starting at ``t`` [s].
    """

    def reset(self, pose, reference): ...

    def step(self, t, pose, reference): ...


@runtime_checkable
class ControllerConfig(Protocol):
    """A scenario's ``[controller]``: a frozen, validated configuration.

    Attributes
    ----------
    compiled : bool
        True when the compiled loop runs it from `as_array` (ADRC, ADRC+,
        PID, SMC, the compiled NMPC); False when `simulate` drives the
        controller `make` returns from Python (the CasADi NMPC).
    reference_size : int
        The shortest reference form the controller accepts: 2 ``(xr, yr)``,
        4 with the reference velocity, 6 with its acceleration.
    """

    compiled: bool
    reference_size: int

    def as_array(self, period, model=None):
        """The kernels' parameter vector for control period ``period`` [s] and the
        nominal plant ``model`` (`bsrtrack.model.BSRParams`)."""

    def make(self, thrusters=None, period=0.02, model=None, trajectory=None):
        """A `Controller` for a robot with these thrusters and nominal model."""


#: What each short reference form gives (the full row gives everything).
_REFERENCE_FORMS = {2: "(xr, yr)", 4: "(xr, yr, vxr, vyr)", 6: "(xr, yr, vxr, vyr, axr, ayr)"}


@njit(cache=True, error_model="numpy")
def _load_reference(src, n, row):
    """Copy ``src[:n]`` into ``row``, derive what a short form leaves out.

    Returns False (``row`` then undefined) if any given number is not finite.
    """
    for i in range(n):
        if not math.isfinite(src[i]):
            return False
        row[i] = src[i]
    if n < N_REF:
        for i in range(n, N_REF):
            row[i] = 0.0
        vx, vy = row[VXR], row[VYR]
        speed2 = vx * vx + vy * vy
        row[PSIR] = math.atan2(vy, vx)
        if speed2 > 1e-18:
            row[RR] = (vx * row[AYR] - vy * row[AXR]) / speed2
    return True


def reference_row(reference, out=None):
    """Reference row (``bsrtrack.kernels.reference``) from a short tuple.

    ``reference`` is ``(xr, yr)``, ``(xr, yr, vxr, vyr)``, ``(xr, yr, vxr,
    vyr, axr, ayr)`` or a full row of 8.  What a short form leaves out is
    zero, and the path heading and its rate are derived from what it gives,
    as `bsrtrack.trajectories.reference_table` does: ``psi_r = atan2(vyr,
    vxr)`` (0 at rest) and, from the 6-number form, ``r_r = (vxr ayr - vyr
    axr) / (vxr^2 + vyr^2)`` (0 at rest; the 4-number form has no
    acceleration, so ``r_r = 0``).  A controller that needs what a form
    leaves out refuses it (`CompiledController.step`).

    Raises
    ------
    InputError
        For another length or a non-finite number.
    """
    row = np.zeros(N_REF) if out is None else out
    src = reference
    if not (isinstance(src, np.ndarray) and src.dtype == np.float64 and src.ndim == 1):
        try:
            src = np.asarray(reference, dtype=np.float64)
        except (TypeError, ValueError, OverflowError):
            raise InputError(f"reference must be 2, 4, 6 or {N_REF} numbers, "
                             f"got {show(reference)}") from None
        if src.ndim != 1:
            raise InputError(f"reference must be 2, 4, 6 or {N_REF} numbers, "
                             f"got shape {src.shape}")
    n = len(src)
    if n != N_REF and n not in _REFERENCE_FORMS:
        raise InputError(f"reference must have 2, 4, 6 or {N_REF} numbers, got {n}")
    if not _load_reference(src, n, row):
        raise InputError(f"reference must be finite, got {show(tuple(src.tolist()), 200)}")
    return row


@njit(cache=True, error_model="numpy")
def _guarded_step(st, saved, cp, q, x, y, psi, row, out):
    """``controller_step``, undone unless its state and outputs stay finite.

    A finite but absurd sample (a pose of 1e308 m) can overflow the
    controller's state; it is then restored (state and outputs) and False
    returned, so the next good sample continues as if this one was skipped.
    ``saved`` has room for both.
    """
    n = st.size
    for i in range(n):
        saved[i] = st[i]
    for i in range(out.size):
        saved[n + i] = out[i]
    KC.controller_step(st, cp, q, x, y, psi, row, 0, out)
    ok = True
    for i in range(st.size):
        ok = ok and math.isfinite(st[i])
    for i in range(4):
        ok = ok and math.isfinite(out[i])
    if not ok:
        for i in range(n):
            st[i] = saved[i]
        for i in range(out.size):
            out[i] = saved[n + i]
    return ok


#: Largest |psi| [rad] of a pose (about 160,000 turns; float64 resolves 1e-10 rad there).
MAX_HEADING = 1e6


def _pose(pose):
    """``(x, y, psi)`` as floats, or InputError (nothing else is touched)."""
    try:
        x, y, psi = pose
        x, y, psi = float(x), float(y), float(psi)
    except (TypeError, ValueError):
        raise InputError(f"pose must be 3 numbers (x, y, psi), got {show(pose)}") from None
    if not math.isfinite(x + y + psi) and not (
            math.isfinite(x) and math.isfinite(y) and math.isfinite(psi)):
        raise InputError(f"pose must be finite, got {(x, y, psi)!r}")
    if abs(psi) > MAX_HEADING:
        # Finite but beyond any robot's turns: float64 keeps no sub-radian precision there,
        # and the unwrapped heading would carry it into every later step.
        raise InputError(f"pose heading must be within +-{MAX_HEADING:g} rad (wrapped or "
                         f"unwrapped), got {psi!r}")
    return x, y, psi



class CompiledController:
    """A compiled controller with the common interface: ``reset`` and ``step``.

    Parameters
    ----------
    config : ADRCConfig, PIDConfig or SMCConfig
    thrusters : ThrusterParams
        The allocator the controller commands.
    period : float
        Control period [s] (0.02 for the paper's 50 Hz).
    model : BSRParams, optional
        The nominal plant for model-based controllers (Table I if None).

    Examples
    --------
    >>> ctrl = ADRCController(ADRCConfig(), period=0.02)
    >>> ctrl.reset(pose=(-1.0, -2.0, 0.785), reference=(-2.0, -2.0, 0.106, 0.106))
    >>> forces = ctrl.step(0.0, (-1.0, -2.0, 0.785), (-2.0, -2.0, 0.106, 0.106))
    """

    def __init__(self, config, thrusters=None, period=0.02, model=None):
        if not (isinstance(period, (int, float)) and period > 0):
            raise ConfigError(f"control period must be > 0 s, got {period!r}")
        if getattr(config, "progress_distance", 0.0) > 0.0:
            raise ConfigError(
                "progress_distance needs the whole reference table (bsrtrack.simulate, "
                "simulate_batch); a controller stepped a row at a time cannot govern the "
                "path parameter: set progress_distance = 0")
        self.config = config
        self.thrusters = thrusters or ThrusterParams()
        self.period = float(period)
        self.params = config.as_array(self.period, model)
        self.q = self.thrusters.as_array()
        self.state = np.zeros(KC.N_CTRL_STATE)
        self.output = np.zeros(KO.N_CTRL_OUT)
        self._saved = np.zeros(KC.N_CTRL_STATE + KO.N_CTRL_OUT)  # to undo a step
        self._row = np.zeros((1, N_REF))
        self._needs = getattr(config, "reference_size", 2)
        self._initialised = False

    def reset(self, pose, reference):
        """Initialise from the first pose and reference.

        Parameters
        ----------
        pose : sequence of 3 floats
            Measured ``(x, y, psi)`` [m, m, rad].
        reference : sequence
            ``(xr, yr)`` [m], optionally with ``(xr', yr')`` [m/s] and
            ``(xr'', yr'')`` [m/s^2], or a full reference row (see
            `reference_row`; ``config.reference_size`` is the shortest form
            this controller accepts).

        Raises
        ------
        InputError
            For a malformed or non-finite pose or reference, or a reference
            shorter than the controller needs; the state is left as it was.
        """
        x, y, psi = _pose(pose)
        self._reference(reference)
        KC.controller_reset(self.state, self.params, x, y, psi, self._row, 0)
        self._initialised = True

    def step(self, t, pose, reference):
        """One control period: returns the propeller forces ``[f1..f4]`` [N].

        ``t`` [s] is accepted for the common controller interface; the
        compiled controllers do not use it.  The first call resets the
        controller if `reset` was not called.  A malformed or non-finite
        pose or reference raises `InputError` before anything changes, and
        so does a finite one so large that the state would overflow (the
        step is undone), so the next good sample continues from the same
        state.
        """
        fresh = not self._initialised
        if fresh:
            self.reset(pose, reference)
        x, y, psi = _pose(pose)
        self._reference(reference)
        if not _guarded_step(self.state, self._saved, self.params, self.q, x, y, psi,
                             self._row, self.output):
            self._initialised = not fresh  # a first sample refused: reset on the next one
            raise InputError(f"pose {(x, y, psi)!r} and reference "
                             f"{show(tuple(self._row[0].tolist()), 200)} overflow the "
                             "controller's state: sample refused, state untouched")
        return self.output[:4].copy()

    def _reference(self, reference):
        n = len(reference) if hasattr(reference, "__len__") else 0
        if n in _REFERENCE_FORMS and n < self._needs:
            uses = "acceleration" if self._needs == 6 else "velocity"
            raise InputError(
                f"{type(self.config).__name__} uses the reference {uses}: give at least "
                f"{_REFERENCE_FORMS[self._needs]} or a full row of {N_REF}, got {n} numbers")
        reference_row(reference, self._row[0])

    def diagnostics(self):
        """The controller's internals now (``bsrtrack.kernels.outputs.DIAGNOSTICS``).

        ADRC: TD outputs, ESO estimates and the unwrapped heading; NaN for
        controllers that have none.  What a trace records.
        """
        KC.controller_diag(self.state, self.params, self.output)
        return self.output[KO.O_DIAG:].copy()

    @property
    def demanded_wrench(self):
        """``(tau_u, tau_r)`` asked of the allocator at the last step [N, N m]."""
        return self.output[KO.O_TAU_U_DEM], self.output[KO.O_TAU_R_DEM]

    @property
    def applied_wrench(self):
        """``(tau_u, tau_r)`` the propellers deliver after allocation [N, N m]."""
        return self.output[KO.O_TAU_U], self.output[KO.O_TAU_R]

    @property
    def scale(self):
        """Allocator scale at the last step (1.0: demand was feasible)."""
        return self.output[KO.O_SCALE]

    def seed_rates(self, vx, vy, r):
        """Start the observers' rate states at the robot's velocity (bumpless recovery).

        ``vx, vy`` [m/s] world-frame velocity, ``r`` [rad/s] yaw rate (a
        fit of recent poses).  ADRC and ADRC+: the X/Y ESOs' and TDs' rate
        states and the yaw ESO's.  Other controllers keep their own reset;
        returns False for them (nothing is changed).
        """
        return bool(KC.controller_seed_rates(self.state, self.params, float(vx), float(vy),
                                             float(r)))
