"""bsrtrack: ADRC trajectory tracking for a biomimetic spherical underwater robot.

Implements "Trajectory Tracking Control for a Biomimetic Spherical Robot
Based on ADRC": the 3-DOF model (eq. 1-4), the H-configuration thrust
allocator (eq. 5-8), the three-ADRC tracking framework (eq. 9-18) and the
closed-loop simulations of Section IV, on numba-compiled kernels.
"""

from ._version import __version__
from .baselines import PIDConfig, SMCConfig
from .batch import BatchResult, simulate_batch
from .checks import check_controller
from .controller import ADRCConfig, ADRCController, ChannelGains
from .errors import BsrtrackError, ConfigError
from .model import BSRParams
from .results import ExperimentResults, load_results
from .scenario import Scenario, list_scenarios, load_scenario
from .simulation import SimulationResult, simulate
from .thrusters import ThrusterParams

__all__ = [
    "ADRCConfig", "ADRCController", "BatchResult", "PIDConfig", "SMCConfig", "check_controller", "BSRParams", "BsrtrackError", "ChannelGains",
    "ConfigError", "ExperimentResults", "Scenario", "SimulationResult", "ThrusterParams", "list_scenarios",
    "load_results", "load_scenario", "simulate", "simulate_batch", "__version__",
]
