"""The controller on the robot: real-time loop, MAVLink link, failsafes, logs, SITL.

``bsrtrack serve`` runs a scenario's compiled controller in real time
against a robot that speaks MAVLink (`serve.serve`); ``bsrtrack sitl`` is a
software-in-the-loop robot that speaks the same messages, built on the
simulator's kernels (`sitl.run_sitl`); every period goes to an MCAP log
(`mcaplog`) that ``bsrtrack log-report`` summarises and ``bsrtrack replay``
re-runs bit for bit (`report`).  The decisions (failsafe states, reference
timing, controller resets) live in one deterministic state machine,
`failsafe.Supervisor`, fed by the events the loop receives: the same code
runs live and in replay.

Conventions (the Interface of docs/deploy.md):

- pose in: ``ATT_POS_MOCAP`` (or ``VISION_POSITION_ESTIMATE``); the paper's
  ``x, y, psi`` are MAVLink's local NED ``x`` (north) [m], ``y`` (east) [m]
  and yaw [rad] (positive clockwise seen from above, i.e. about NED's
  down axis), taken directly; ``z``, roll and pitch are ignored;
- forces out: ``SET_ACTUATOR_CONTROL_TARGET`` group 0,
  ``controls[i] = f_(i+1) / f_max`` for ``i = 0..3`` (propellers numbered
  as in eq. 5), ``controls[4..7] = 0``, ``time_usec`` echoing the pose it
  answers;
- ``HEARTBEAT`` at 1 Hz both ways, ``STATUSTEXT`` on every failsafe entry and
  exit, the safe output and a ``STATUSTEXT`` at the end and on SIGTERM/SIGINT;
- only the robot's ids (``--robot-id``, at its address) drive the
  controller, only ground stations' (``--ground-id``) start it, and with
  ``--key`` (``bsrtrack keygen``) every packet is MAVLink 2 signed
  (`link.Link`).

Importing this package needs pymavlink and mcap only when a link or a log
is opened (``pip install "bsrtrack[deploy]"``).
"""

__all__ = ["CAUSES", "FailsafeConfig", "Supervisor", "Faults", "serve", "run_sitl", "replay_log",
           "summarize_log", "read_log"]

_WHERE = {"CAUSES": "failsafe", "FailsafeConfig": "failsafe", "Supervisor": "failsafe",
          "Faults": "sitl", "run_sitl": "sitl", "serve": "serve", "replay_log": "report",
          "summarize_log": "report", "read_log": "mcaplog"}


def __getattr__(name):
    # Lazy: the command line registers the deploy commands without importing numba.
    if name in _WHERE:
        import importlib
        return getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
