"""What one control step of any controller writes: forces, wrench, internals.

Every controller (compiled or driven from Python) fills the same output
vector ``out`` (``O_*``).  The first four slots are the propeller forces
[N], so the allocator writes into ``out`` directly.  The internals
(``DIAGNOSTICS``) are what a trace records of the controller's state: the
ADRC's TD outputs and ESO estimates and its unwrapped heading; NaN for a
controller that has none.
"""

from .layout import Layout

DIAGNOSTICS = Layout("controller internals", [
    "td_x1", "td_x2", "td_y1", "td_y2", "td_psi1", "td_psi2",
    "eso_x1", "eso_x2", "eso_x3", "eso_y1", "eso_y2", "eso_y3",
    "eso_psi1", "eso_psi2", "eso_psi3", "psi_unwrapped",
])
DIAG_NAMES = DIAGNOSTICS.names
N_DIAG = DIAGNOSTICS.size

OUTPUTS = Layout("controller outputs", [
    "f1", "f2", "f3", "f4", "tau_u_dem", "tau_r_dem", "tau_u", "tau_r", "scale", "psi_d",
    ("diag", DIAGNOSTICS),
])
O_F1 = OUTPUTS.block("f1 f2 f3 f4", start=0)  # the allocator writes out[0:4]
O_TAU_U_DEM, O_TAU_R_DEM, O_TAU_U, O_TAU_R, O_SCALE, O_PSI_D = OUTPUTS.at(
    "tau_u_dem tau_r_dem tau_u tau_r scale psi_d")
O_DIAG = OUTPUTS.block(["diag_" + n for n in DIAG_NAMES])
N_CTRL_OUT = OUTPUTS.size

