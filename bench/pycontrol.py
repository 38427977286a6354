"""The paper's closed loop built with python-control, for the benchmarks.

Two forms, both on the plain-Python controller of ``baseline.py``:

- ``discrete``: one discrete-time ``nlsys`` (dt = control period) whose update
  runs the controller, the disturbance and the RK4 substeps, simulated by one
  ``input_output_response`` call.  Same arithmetic as bsrtrack.
- ``continuous``: the plant as a continuous-time ``nlsys``
  (``bsrtrack.interop.plant_system``); the loop calls
  ``input_output_response`` once per control period with the propeller
  wrench held (python-control cannot interconnect a continuous plant with a
  discrete controller), so the plant is integrated by scipy's RK45.

The package's own closed loop as an ``nlsys`` (its kernels, stepped by
python-control) is ``bsrtrack.interop.closed_loop_system``.
"""

import math

import baseline
import numpy as np


def _setup(sc, seed):
    P = baseline.Params(sc)
    m = (sc.plant.m11, sc.plant.m22, sc.plant.m33, sc.plant.d11, sc.plant.d22, sc.plant.d33)
    key = baseline.mix64((seed * baseline.GOLDEN + baseline.GOLDEN) & baseline.MASK)
    st0 = list(sc.initial.pose) + list(sc.initial.velocity)
    return P, m, key, st0


def discrete(sc, seed=0, n_steps=None):
    """States at the control instants, shape (n, 6), from a discrete-time nlsys."""
    import control as ct
    P, m, key, st0 = _setup(sc, seed)
    h, sub = P.h, sc.simulation.substeps
    n = sc.simulation.n_steps if n_steps is None else n_steps

    def update(t, x, u, params):
        k = int(round(t / h))
        st = list(x[:6])
        s = list(x[6:])
        ref = baseline.reference(sc, k * h)
        _, tu, tr = baseline.controller_step(P, s, (st[0], st[1], baseline.wrap(st[2])), ref)
        du, dv, dr = baseline.disturbance(sc, key, k)
        tau = (tu + du, dv, tr + dr)
        for _ in range(sub):
            st = baseline.rk4(st, tau, m, h / sub)
        return np.array(st + s)

    pose0 = (st0[0], st0[1], baseline.wrap(st0[2]))
    s0 = baseline.controller_reset(P, pose0, baseline.reference(sc, 0.0))
    sys = ct.nlsys(update, None, inputs=0, states=len(st0) + len(s0), dt=h, name="bsr_loop")
    T = np.arange(n) * h
    resp = ct.input_output_response(sys, T, 0.0, X0=np.array(st0 + s0))
    return resp.states[:6].T


def continuous(sc, seed=0, n_steps=500):
    """States at the control instants from a continuous plant nlsys, shape (n, 6)."""
    import control as ct

    from bsrtrack.interop import plant_system
    P, m, key, st0 = _setup(sc, seed)
    h = P.h
    plant = plant_system(sc.plant)
    st = np.array(st0, dtype=float)
    s = None
    out = []
    for k in range(n_steps):
        ref = baseline.reference(sc, k * h)
        pose = (st[0], st[1], baseline.wrap(st[2]))
        if s is None:
            s = baseline.controller_reset(P, pose, ref)
        _, tu, tr = baseline.controller_step(P, s, pose, ref)
        du, dv, dr = baseline.disturbance(sc, key, k)
        out.append(st.copy())
        tau = np.array([tu + du, dv, tr + dr])
        resp = ct.input_output_response(plant, [k * h, (k + 1) * h], np.column_stack([tau, tau]),
                                        X0=st, solve_ivp_kwargs={"rtol": 1e-8, "atol": 1e-10})
        st = resp.states[:, -1]
    return np.array(out)


if __name__ == "__main__":
    import time

    import bsrtrack as bt
    sc = bt.load_scenario("paper-circle")
    t = time.perf_counter()
    S = discrete(sc, n_steps=1000)
    print("discrete", 1000 / (time.perf_counter() - t), "steps/s",
          np.abs(S - bt.simulate(sc).trace[:1000, 1:7]).max())
    t = time.perf_counter()
    S = continuous(sc, n_steps=200)
    print("continuous", 200 / (time.perf_counter() - t), "steps/s",
          np.abs(S - bt.simulate(sc).trace[:200, 1:7]).max(), math.pi)
