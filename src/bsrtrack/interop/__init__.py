"""bsrtrack in other tools' terms: python-control systems and the ADRC loops' frequency response.

``plant_system`` and ``closed_loop_system`` are ``control.NonlinearIOSystem``
objects over the package's own kernels; ``ladrc_channel`` is the discrete
linear ADRC of one channel as ``control.StateSpace`` objects, and
``channel_margins`` its gain, phase and delay margins.  Needs python-control
(``pip install "bsrtrack[control]"``); ``import bsrtrack`` does not import it.
The Gymnasium environments are in ``bsrtrack.gym``.
"""

from .ladrc import LADRCChannel, channel_margins, ladrc_channel, scenario_channels
from .systems import (
    PLANT_INPUTS,
    STATE_NAMES,
    closed_loop_state_names,
    closed_loop_system,
    closed_loop_x0,
    plant_system,
)

__all__ = ["plant_system", "closed_loop_system", "closed_loop_x0", "closed_loop_state_names",
           "ladrc_channel", "channel_margins", "scenario_channels", "LADRCChannel",
           "STATE_NAMES", "PLANT_INPUTS"]
