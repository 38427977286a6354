"""The BSR and its closed loop as python-control ``NonlinearIOSystem`` objects.

Both systems evaluate the package's own compiled kernels: the plant's
right-hand side is ``bsrtrack.kernels.model.bsr_deriv`` (eq. 3-4), and one
period of the closed loop is the simulator's ``camera_measure``,
``controller_step`` and ``advance_period``, so ``input_output_response``
on the closed loop reproduces `bsrtrack.simulate` step for step.
"""

import numpy as np

from ..errors import ConfigError
from ..kernels import camera as Kc
from ..kernels import controllers as KC
from ..kernels import environment as Ke
from ..kernels import loop as L
from ..kernels import pid as Kp
from ..kernels import smc as Ks
from ..kernels import tracking as Kt
from ..kernels.actuators import actuators_ideal
from ..kernels.model import bsr_deriv
from ..kernels.outputs import N_CTRL_OUT
from ..model import BSRParams
from ..scenario import Scenario, load_scenario
from ..simulation import reference_for, scenario_vectors

__all__ = ["plant_system", "closed_loop_system", "closed_loop_x0", "closed_loop_state_names",
           "STATE_NAMES", "PLANT_INPUTS"]

#: Plant state ``[x, y, psi, u, v, r]`` [m, m, rad, m/s, m/s, rad/s].
STATE_NAMES = ("x", "y", "psi", "u", "v", "r")
#: Plant inputs: generalised force, control plus disturbance [N, N, N m] (eq. 4).
PLANT_INPUTS = ("tau_u", "tau_v", "tau_r")
#: External inputs of the closed loop: forces added to the scenario's disturbance.
LOOP_INPUTS = ("tau_du", "tau_dv", "tau_dr")


def plant_system(params=None, *, name="bsr"):
    """The BSR (eq. 3-4) as a continuous-time ``control.NonlinearIOSystem``.

    Parameters
    ----------
    params : BSRParams, optional
        Table I by default.
    name : str

    Returns
    -------
    control.NonlinearIOSystem
        States and outputs ``x, y, psi, u, v, r``; inputs ``tau_u, tau_v,
        tau_r``; system parameters ``vcx, vcy`` (an ocean current [m/s],
        default 0), settable through ``params={"vcx": ...}`` of
        ``input_output_response``, ``linearize`` and ``find_eqpt``.

    Examples
    --------
    >>> import control as ct
    >>> sys = plant_system()
    >>> ss = ct.linearize(sys, np.zeros(6), np.zeros(3))   # x' = u, u' = (tau_u - d11 u)/m11 ...
    """
    import control as ct
    p = (params or BSRParams()).as_array()

    def update(t, x, u, prm):
        return np.array(bsr_deriv(x[2], x[3], x[4], x[5], u[0], u[1], u[2], p,
                                  float(prm.get("vcx", 0.0)), float(prm.get("vcy", 0.0))))

    return ct.nlsys(update, None, states=list(STATE_NAMES), inputs=list(PLANT_INPUTS),
                    outputs=list(STATE_NAMES), name=name, params={"vcx": 0.0, "vcy": 0.0})


def _controller_state_names(ctype):
    """Names of the controller's state entries, from its kernel's field table."""
    table = {KC.TYPE_ADRC: Kt.ADRC_STATE, KC.TYPE_PID: Kp.PID_STATE, KC.TYPE_SMC: Ks.SMC_STATE}
    prefix = {KC.TYPE_ADRC: "adrc", KC.TYPE_PID: "pid", KC.TYPE_SMC: "smc"}[ctype]
    return [f"{prefix}_{n}" for n in table[ctype].names]


class _StateMap:
    """Where each part of the loop's state sits in the system's state vector."""

    def __init__(self, scenario, v):
        self.ctype = int(v.controller[0])
        ctrl = _controller_state_names(self.ctype)
        names = list(STATE_NAMES) + ctrl
        self.st = slice(6, len(names))
        # Parts that are constant in the paper's loop are states only when they move.
        self.fa = self.cur = self.cs = None
        if not actuators_ideal(v.propellers):
            self.fa = slice(len(names), len(names) + 4)
            names += [f"f{i + 1}_act" for i in range(4)]
        if v.disturbance[Ke.DP_GM_SIGMA] > 0.0:
            self.cur = slice(len(names), len(names) + Ke.N_CURRENT_STATE)
            names += ["current_gm_x", "current_gm_y"]
        cam = v.camera
        if not (cam[Kc.CAM_RATIO] == 1 and cam[Kc.CAM_LATENCY] == 0 and cam[Kc.CAM_DROP] == 0
                and not cam[Kc.CAM_SX:Kc.CAM_SPSI + 1].any()):
            self.cs = slice(len(names), len(names) + Kc.N_CAMERA_STATE)
            names += [f"camera_{n}" for n in Kc.CAMERA_STATE.names]
        self.names = names


def _prepare(scenario):
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    if not scenario.controller.compiled or hasattr(scenario.controller, "preview"):
        # The NMPC's plan and covariance are no system states here.
        raise ConfigError("closed_loop_system needs a compiled controller (adrc, adrc-plus, pid, "
                          f"smc), got {type(scenario.controller).__name__}")
    if len(scenario.disturbance.events) >= Ke.MAX_EVENTS:
        raise ConfigError(f"closed_loop_system adds its input as a force event: at most "
                          f"{Ke.MAX_EVENTS - 1} disturbance.events, got "
                          f"{len(scenario.disturbance.events)}")
    v = scenario_vectors(scenario)
    return scenario, v, _StateMap(scenario, v)


def closed_loop_state_names(scenario):
    """State names of `closed_loop_system` for ``scenario``."""
    return tuple(_prepare(scenario)[2].names)


def closed_loop_x0(scenario):
    """Initial state of `closed_loop_system`: the scenario's pose and velocity, propellers
    at ``f_static``, every other state zero (the controller resets itself at ``t = 0``)."""
    scenario, v, lay = _prepare(scenario)
    x0 = np.zeros(len(lay.names))
    x0[:6] = v.x0
    if lay.fa is not None:
        x0[lay.fa] = scenario.thrusters.f_static
    return x0


def closed_loop_system(scenario, *, seed=None, name=None):
    """One control period of the scenario's closed loop as a discrete-time ``NonlinearIOSystem``.

    The update at ``t = k h`` is what `bsrtrack.simulate` does in period
    ``k``: the camera measures, the controller steps (and resets at
    ``t = 0``), and the plant is integrated over the period with the
    forces held, the propellers responding and the scenario's disturbance
    acting.  The external inputs are added to that disturbance as a force
    held over the period.  Drive it with ``T = np.arange(n) * h`` from
    `closed_loop_x0`.

    Parameters
    ----------
    scenario : Scenario or str
        Any scenario with a compiled controller.  For a loop without the
        scenario's random forces, set ``disturbance.kind = "none"``.
    seed : int, optional
        Seed of the random streams (default ``scenario.simulation.seed``).
    name : str, optional

    Returns
    -------
    control.NonlinearIOSystem
        ``dt`` = the control period; inputs ``tau_du, tau_dv, tau_dr`` [N,
        N, N m]; outputs the plant state ``x .. r``; states the plant state,
        the controller's state (`closed_loop_state_names`) and, where they
        move, the delivered propeller forces, the current's Gauss-Markov part
        and the camera's buffer.  ``linearize`` it at ``t > 0``: at ``t = 0``
        the controller resets.
    """
    import control as ct
    scenario, v, lay = _prepare(scenario)
    h = float(v.sim[L.SP_H])
    n_sub = int(v.sim[L.SP_SUBSTEPS])
    key_d, key_cam, key_c = (np.uint64(k) for k in L.stream_keys(
        scenario.simulation.seed if seed is None else int(seed)))
    ref = reference_for(scenario)
    n_ref = ref.shape[0]
    dp = v.disturbance.copy()
    n_ev = int(dp[Ke.DP_N_EVENTS])
    ev = Ke.DP_EVENTS + Ke.N_EVENT * n_ev
    dp[Ke.DP_N_EVENTS] = n_ev + 1
    dp[ev + Ke.EV_KIND] = Ke.EVENT_STEP
    dp[ev + Ke.EV_T0] = -np.inf
    fs = scenario.thrusters.f_static
    n_ctrl = lay.st.stop - lay.st.start

    def update(t, xs, u, prm):
        k = int(round(t / h))
        row = ref if k < n_ref else np.ascontiguousarray(
            scenario.trajectory.table(np.array([k * h])))
        kr = k if k < n_ref else 0
        x = np.array(xs[:6], dtype=np.float64)
        st = np.zeros(KC.N_CTRL_STATE)
        st[:n_ctrl] = xs[lay.st]
        fa = np.array(xs[lay.fa], dtype=np.float64) if lay.fa else np.full(4, fs)
        cur = np.array(xs[lay.cur], dtype=np.float64) if lay.cur else np.zeros(2)
        cs = np.array(xs[lay.cs], dtype=np.float64) if lay.cs else np.zeros(Kc.N_CAMERA_STATE)
        pose = np.zeros(3)
        out = np.zeros(N_CTRL_OUT)
        tau_d = np.zeros(3)
        Kc.camera_measure(v.camera, cs, x, k, key_cam, pose)
        if k == 0:
            KC.controller_reset(st, v.controller, pose[0], pose[1], pose[2], row, kr)
        KC.controller_step(st, v.controller, v.thrusters, pose[0], pose[1], pose[2], row, kr, out)
        dpk = dp.copy()
        dpk[ev + Ke.EV_TU:ev + Ke.EV_TR + 1] = u
        L.advance_period(x, out, v.plant, v.thrusters, dpk, v.propellers, cur, fa, key_d, key_c,
                         k, t, h, n_sub, tau_d)
        new = np.empty(len(lay.names))
        new[:6] = x
        new[lay.st] = st[:n_ctrl]
        for part, value in ((lay.fa, fa), (lay.cur, cur), (lay.cs, cs)):
            if part is not None:
                new[part] = value
        return new

    def output(t, xs, u, prm):
        return np.asarray(xs[:6])

    return ct.nlsys(update, output, dt=h, states=lay.names, inputs=list(LOOP_INPUTS),
                    outputs=list(STATE_NAMES), name=name or f"{scenario.name}-loop")
