"""What became of a run, and how a command exits: the one vocabulary.

Every layer that reports an outcome uses these values: `simulate` and
`simulate_batch` (``status``), the command line (exit codes), the
comparison protocol, sweeps and tuning (which count ``lost`` runs),
Gymnasium (``info["status"]``) and `bsrtrack serve` (why it stopped).

The members are `enum.StrEnum`, so they are their own strings: they
compare equal to ``"tracking"``, serialise to JSON and Parquet as such, and
numpy holds them as ``<U`` strings.  Code compares against the members.
"""

from enum import IntEnum, StrEnum

from .kernels import loop as _loop

__all__ = ["EXIT_USAGE", "Outcome", "RunStatus", "StopReason", "exit_code", "finished", "is_lost"]

#: Exit status of any command for a user error (one line, no traceback).
EXIT_USAGE = 2


class RunStatus(StrEnum):
    """What became of one closed-loop run (simulated, batched or on the robot).

    A run that finished is ``TRACKING`` when e_d stays within
    ``simulation.lost_distance`` over the final ``steady_window`` (see
    `bsrtrack.simulation.run_status` for the exact rule), ``LOST`` when it
    finished with finite states but farther; ``DIVERGED`` when a state became
    non-finite or absurd; ``FAILED`` when the controller or its solver raised.
    """

    TRACKING = "tracking"
    LOST = "lost"
    DIVERGED = "diverged"
    FAILED = "failed"

    @property
    def exit_code(self):
        """Exit status of ``bsrtrack run`` (and ``sitl``) for a run with this status."""
        return _EXIT[self]


_EXIT = {RunStatus.TRACKING: 0, RunStatus.LOST: 3, RunStatus.DIVERGED: 1, RunStatus.FAILED: 1}


def exit_code(status):
    """Exit status for ``status`` (a `RunStatus` or its string)."""
    return RunStatus(status).exit_code


def finished(status):
    """Boolean mask (or bool) of runs that ran to the end: tracking or lost, not diverged or failed.

    Parameters
    ----------
    status : str or array_like of str
    """
    import numpy as np
    s = np.asarray(status)
    out = (s == RunStatus.TRACKING) | (s == RunStatus.LOST)
    return bool(out) if out.ndim == 0 else out


def is_lost(status):
    """Whether runs lost the path: the one definition of "lost".

    Used by `bsrtrack.simulation.run_status` (and so ``bsrtrack run``'s exit
    code), the comparison protocol, sweeps and tuning.  A run is lost unless
    its status is ``tracking``: it finished with e_d at most
    ``simulation.lost_distance`` at every control instant of the final
    ``steady_window`` (not on average).  ``status`` may be an array.
    """
    import numpy as np
    return np.asarray(status) != RunStatus.TRACKING


class Outcome(IntEnum):
    """How the compiled loop ended (its return code, ``bsrtrack.kernels.loop.OUTCOME_*``)."""

    COMPLETED = _loop.OUTCOME_COMPLETED
    NONFINITE = _loop.OUTCOME_NONFINITE
    OUT_OF_BOUNDS = _loop.OUTCOME_OUT_OF_BOUNDS
    CONTROLLER_ERROR = _loop.OUTCOME_CONTROLLER_ERROR

    @property
    def label(self):
        """The outcome's name in results (``"completed"``, ``"nonfinite"``, ...)."""
        return _loop.OUTCOME_NAMES[self.value]


class StopReason(StrEnum):
    """Why `bsrtrack serve` stopped (``summary["stopped"]``).

    The summary's ``stopped_detail`` says more: how long no pose came
    (``IDLE``), which signal ended it (``TERMINATED``).  Each of them sends
    the safe output and a STATUSTEXT before ``serve`` exits.
    """

    COMPLETED = "completed"
    INTERRUPTED = "interrupted"
    TERMINATED = "terminated"
    IDLE = "idle"

    @property
    def ok(self):
        """True for an orderly stop (exit status 0 of ``bsrtrack serve``): all of them."""
        return self in (StopReason.COMPLETED, StopReason.INTERRUPTED, StopReason.TERMINATED,
                        StopReason.IDLE)
