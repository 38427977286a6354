"""Compiled NMPC: a Gauss-Newton real-time iteration on the problem of ``bsrtrack.nmpc``.

The optimal-control problem is the CasADi baseline's: over ``intervals``
shooting intervals of ``dt`` [s] (24 s in 0.8 s by default) the nominal
model (eq. 3-4 through the plant's own ``model.rk4_step``, ``substeps``
RK4 steps per interval) with the body-frame disturbance ``d = (d_u, d_v,
d_r)`` of the EKF held over the horizon; cost

    sum_j w_j [q_pos |p_j - p_ref,j|^2 + q_vel |v_j - v_ref,j|^2]
    + sum_j [r_force |f_j - f_static|^2 + r_rate |f_j - f_(j-1)|^2],

``w_N = terminal_weight``, ``v`` the inertial velocity, ``f_(-1)`` the
forces applied last.

Inputs.  Eq. (6) writes each force as ``f_static + s_i`` with ``s = -w1,
+w1, +w2, -w2`` for ``w1 = tau_u/4 + tau_r/(4a)`` and ``w2 = tau_u/4 -
tau_r/(4a)`` (``kernels.thrust``), so ``tau_u = 2 (w1 + w2)``, ``tau_r =
2 a (w1 - w2)`` and ``sum_i (f_i - f_static)^2 = 2 (w1^2 + w2^2)``.  With
``|w| <= c = min(f_max - f_static, f_static - f_min)`` the two inputs
describe exactly the forces the allocator delivers: this is an exact
reparametrisation, not an approximation.  Four free forces have two more
directions (common modes of the pairs f1, f2 and f3, f4) that produce no
wrench: with symmetric bounds (the paper's) they only cost and shrink the
reachable wrench, so the four-force optimum has them at zero and the two
problems have the same solution.  With asymmetric bounds the four-force
problem could reach a larger wrench in one direction through a common mode
the allocator never produces; the box here is the allocator's set.

Solution.  Every ``resolve_every`` periods: shift the previous plan to the
new time, then ``iterations`` Gauss-Newton steps: simulate along the plan,
linearise (central differences of the model kernel), condense onto the
inputs (single shooting: the Hessian is ``J^T J`` of the stacked weighted
residuals, in ``2 N`` variables), and solve the box-constrained QP
(``kernels.qp.box_qp``, warm-started from the shifted active set); the step
is halved (up to ``LINE_SEARCH_STEPS`` times) while it would raise the cost,
a guard for solves far from the path (the full step otherwise).  One
iteration is the real-time iteration; more iterate to the optimum (the
forces of the first interval reach IPOPT's to 1e-7 N after 30 from a state
off the path).  A solve
whose QP hits its iteration cap or fails, or whose plan is not finite, is
failed: it is counted (``failed``) and the previous plan, advanced in
time, stays in force (``f_static`` without one), as in ``bsrtrack.nmpc``.
Between solves the plan's current interval is applied.

Parameters ``cp`` follow ``NMPC_PARAMS``; the state ``NMPC_STATE``, followed
by ``nmpc_scratch_size(N)`` slots of work space (the Hessian, sensitivities,
QP and EKF temporaries: 9,204 slots, 74 kB, for N = 30).  The closed loop is
compiled without numba's memory management (``loop._loop``), so nothing
here allocates: the loop appends these slots to its work vector for this
controller only (``controllers.controller_scratch``), and the other
controllers' vectors keep their size.
"""

import math

import numpy as np
from numba import njit

from .common import wrap_angle
from .ekf import EKF_SCRATCH, NZ, ekf_reset, ekf_update
from .guidance import filtered_rate
from .layout import Layout, require
from .model import PLANT, rk4_step
from .outputs import O_PSI_D, O_SCALE, O_TAU_R, O_TAU_R_DEM, O_TAU_U, O_TAU_U_DEM
from .qp import QP_OK, box_qp, qp_scratch_size
from .reference import VXR, VYR, XR, YR
from .thrust import A_ARM, F_MAX, F_MIN, F_STATIC, wrench_kernel

#: Most shooting intervals (the plan lives in the state vector).
MAX_INTERVALS = 64
EST_EKF, EST_DIFFERENCE = 0, 1

NMPC_PARAMS = Layout("NMPC parameters", [
    "type", "h", ("model", PLANT), "intervals", "dt", "substeps", "resolve_every",
    "q_pos", "q_vel", "r_force", "r_rate", "terminal_weight", "iterations", "qp_max_iter",
    "estimator", "tf", ("ekf_q", NZ), ("ekf_r", 3),
])
(NP_H, NP_MODEL, NP_N, NP_DT, NP_SUB, NP_RESOLVE, NP_QPOS, NP_QVEL, NP_RF, NP_RR, NP_TW,
 NP_ITERS, NP_QPMAX, NP_EST, NP_TF, NP_EKF_Q, NP_EKF_R) = NMPC_PARAMS.at(
    "h model intervals dt substeps resolve_every q_pos q_vel r_force r_rate terminal_weight "
    "iterations qp_max_iter estimator tf ekf_q ekf_r")
require(NMPC_PARAMS.block(["model_" + n for n in PLANT.names]) == NP_MODEL,
        "NMPC parameters: the model block must be consecutive")
N_NMPC_PARAMS = NMPC_PARAMS.size

NMPC_STATE = Layout("NMPC state", [
    "k",            # periods since reset
    "k_plan",       # period of the plan's node 0
    "has_plan",     # 1 once a solve succeeded
    "solves", "failed", "qp_iters",  # counts (qp_iters: the most in one solve)
    "last_status",  # QP status of the last solve (kernels.qp.QP_*; -1: non-finite plan)
    ("w_app", 2),   # inputs applied over the current period
    "psi_last", "psi_unwrap",
    ("prev", 3), ("rate", 3),  # the difference estimator
    ("z", NZ), ("P", NZ * NZ),  # the EKF
    ("plan", 2 * MAX_INTERVALS), ("act", 2 * MAX_INTERVALS),
])
(NS_K, NS_KPLAN, NS_HAS_PLAN, NS_SOLVES, NS_FAILED, NS_QPIT, NS_STATUS, NS_WAPP, NS_PSI_LAST,
 NS_PSI_UNWRAP, NS_PREV, NS_RATE, NS_Z, NS_P, NS_PLAN, NS_ACT) = NMPC_STATE.at(
    "k k_plan has_plan solves failed qp_iters last_status w_app psi_last psi_unwrap prev rate "
    "z P plan act")
N_NMPC_STATE = NMPC_STATE.size
#: The residuals of one node: x, y, vx, vy.
NO = 4
#: Halvings of the step before the last (smallest) one is taken anyway.
LINE_SEARCH_STEPS = 8


@njit(cache=True, error_model="numpy")
def interval_step(x, w1, w2, d, p, a, dt, n_sub):
    """Advance ``x`` (6,) in place over one interval of ``dt`` [s] with inputs
    ``(w1, w2)`` [N] held and the disturbance ``d`` (3,) added to the wrench."""
    tu = 2.0 * (w1 + w2) + d[0]
    tr = 2.0 * a * (w1 - w2) + d[2]
    hs = dt / n_sub
    for _ in range(n_sub):
        rk4_step(x, tu, d[1], tr, p, hs)


@njit(cache=True, error_model="numpy")
def interval_jacobians(x, w1, w2, d, p, a, dt, n_sub, xn, A, B, tmp):
    """``xn`` = `interval_step` of ``x``; ``A`` (6, 6), ``B`` (6, 2): its Jacobians
    in the state and the inputs, by central differences (``x, y`` do not enter
    the model: their columns are the identity).  ``tmp``: 12 slots of scratch."""
    for i in range(6):
        xn[i] = x[i]
    interval_step(xn, w1, w2, d, p, a, dt, n_sub)
    xp = tmp[0:6]
    xm = tmp[6:12]
    for i in range(6):
        for j in range(2):
            A[i, j] = 1.0 if i == j else 0.0
    for j in range(2, 8):
        for i in range(6):
            xp[i] = x[i]
            xm[i] = x[i]
        up, um, vp, vm = w1, w1, w2, w2
        if j < 6:
            e = 1e-6 * (1.0 + abs(x[j]))
            xp[j] += e
            xm[j] -= e
        elif j == 6:
            e = 1e-6 * (1.0 + abs(w1))
            up, um = w1 + e, w1 - e
        else:
            e = 1e-6 * (1.0 + abs(w2))
            vp, vm = w2 + e, w2 - e
        interval_step(xp, up, vp, d, p, a, dt, n_sub)
        interval_step(xm, um, vm, d, p, a, dt, n_sub)
        for i in range(6):
            dv = (xp[i] - xm[i]) / (2.0 * e)
            if j < 6:
                A[i, j] = dv
            else:
                B[i, j - 6] = dv


@njit(cache=True, error_model="numpy")
def reference_node(ref, k, offset, col):
    """Reference column ``col`` at row ``k + offset`` (fractional: interpolated),
    clamped to the table's last row."""
    last = ref.shape[0] - 1
    pos = min(k + offset, float(last))
    i = int(math.floor(pos))
    f = pos - i
    if i >= last:
        return ref[last, col]
    return (1.0 - f) * ref[i, col] + f * ref[i + 1, col]


@njit(cache=True, error_model="numpy")
def node_residuals(x, ref, k, offset, res):
    """``res`` (4,) = position and inertial-velocity errors of state ``x`` against the
    reference ``offset`` rows after ``k``; returns the velocity ``(vx, vy)``."""
    cs, sn = math.cos(x[2]), math.sin(x[2])
    vx, vy = cs * x[3] - sn * x[4], sn * x[3] + cs * x[4]
    res[0] = x[0] - reference_node(ref, k, offset, XR)
    res[1] = x[1] - reference_node(ref, k, offset, YR)
    res[2] = vx - reference_node(ref, k, offset, VXR)
    res[3] = vy - reference_node(ref, k, offset, VYR)
    return vx, vy


@njit(cache=True, error_model="numpy")
def input_cost(cp, w_last, w):
    """Force and rate cost of the inputs ``w`` (2N,), halved (see `gn_qp`)."""
    cost = 0.0
    for c in range(2 * int(cp[NP_N])):
        dw = w[c] - (w_last[c] if c < 2 else w[c - 2])
        cost += cp[NP_RF] * w[c] ** 2 + cp[NP_RR] * dw * dw
    return cost


@njit(cache=True, error_model="numpy")
def plan_cost(cp, q, x0, d, w_last, ref, k, w, tmp):
    """The cost (halved) of plan ``w`` from ``x0``: the merit of the line search
    (``tmp``: 10 slots)."""
    n = int(cp[NP_N])
    p = cp[NP_MODEL:NP_MODEL + 6]
    rows = cp[NP_DT] / cp[NP_H]
    x, res = tmp[0:6], tmp[6:10]
    for i in range(6):
        x[i] = x0[i]
    cost = 0.0
    for j in range(n + 1):
        if j > 0:
            interval_step(x, w[2 * j - 2], w[2 * j - 1], d, p, q[A_ARM], cp[NP_DT],
                          int(cp[NP_SUB]))
        node_residuals(x, ref, k, j * rows, res)
        wj = cp[NP_TW] if j == n else 1.0
        cost += 0.5 * wj * (cp[NP_QPOS] * (res[0] ** 2 + res[1] ** 2)
                            + cp[NP_QVEL] * (res[2] ** 2 + res[3] ** 2))
    return cost + input_cost(cp, w_last, w)


@njit(cache=True, error_model="numpy")
def gn_qp(cp, q, x0, d, w_last, ref, k, w, H, g, scratch):
    """The Gauss-Newton QP of the plan ``w`` (2N,) from ``x0`` (6,): ``H`` (2N, 2N)
    and ``g`` (2N,) of ``0.5 dw^T H dw + g^T dw`` (the cost halved).  Returns
    the cost at ``w`` (halved).  ``scratch``: ``16 N + 80`` slots."""
    n = int(cp[NP_N])
    nv = 2 * n
    p = cp[NP_MODEL:NP_MODEL + 6]
    a = q[A_ARM]
    dt, n_sub = cp[NP_DT], int(cp[NP_SUB])
    rows = dt / cp[NP_H]
    qpos, qvel, rf, rr = cp[NP_QPOS], cp[NP_QVEL], cp[NP_RF], cp[NP_RR]
    for i in range(nv):
        g[i] = 0.0
        for j in range(nv):
            H[i, j] = 0.0
    S = scratch[0:6 * nv].reshape((6, nv))  # d x_j / d w (columns >= 2j are zero)
    Sn = scratch[6 * nv:12 * nv].reshape((6, nv))
    Y = scratch[12 * nv:16 * nv].reshape((NO, nv))
    o = 16 * nv
    x, xn, res = scratch[o:o + 6], scratch[o + 6:o + 12], scratch[o + 12:o + 16]
    A = scratch[o + 16:o + 52].reshape((6, 6))
    B = scratch[o + 52:o + 64].reshape((6, 2))
    tmp = scratch[o + 64:o + 76]
    for i in range(6):
        x[i] = x0[i]
    cost = 0.0
    for j in range(n + 1):
        if j > 0:
            interval_jacobians(x, w[2 * j - 2], w[2 * j - 1], d, p, a, dt, n_sub, xn, A, B,
                               tmp)
            m = 2 * (j - 1)  # S_j = A S_(j-1) + B at columns m, m+1
            for r in range(6):
                for c in range(m):
                    s = 0.0
                    for t in range(6):
                        s += A[r, t] * S[t, c]
                    Sn[r, c] = s
                Sn[r, m], Sn[r, m + 1] = B[r, 0], B[r, 1]
            for r in range(6):
                for c in range(m + 2):
                    S[r, c] = Sn[r, c]
                x[r] = xn[r]
        wj = cp[NP_TW] if j == n else 1.0
        cs, sn = math.cos(x[2]), math.sin(x[2])
        vx, vy = node_residuals(x, ref, k, j * rows, res)
        wt0, wt2 = wj * qpos, wj * qvel
        cost += 0.5 * (wt0 * (res[0] ** 2 + res[1] ** 2) + wt2 * (res[2] ** 2 + res[3] ** 2))
        if j == 0:
            continue
        nc = 2 * j
        # Output Jacobian C (x, y, vx, vy by x, y, psi, u, v, r) times S.
        for c in range(nc):
            Y[0, c] = S[0, c]
            Y[1, c] = S[1, c]
            Y[2, c] = -vy * S[2, c] + cs * S[3, c] - sn * S[4, c]
            Y[3, c] = vx * S[2, c] + sn * S[3, c] + cs * S[4, c]
        for o in range(NO):
            wt = wt0 if o < 2 else wt2
            if wt == 0.0:
                continue
            for c in range(nc):
                yc = wt * Y[o, c]
                g[c] += yc * res[o]
                for c2 in range(c + 1):
                    H[c, c2] += yc * Y[o, c2]
    # Inputs: r_force sum |f - f_static|^2 = 2 r_force |w|^2; the same for the rates.
    cost += input_cost(cp, w_last, w)
    for j in range(n):
        for i in range(2):
            c = 2 * j + i
            prev = w_last[i] if j == 0 else w[c - 2]
            dw = w[c] - prev
            H[c, c] += 2.0 * rf + 2.0 * rr
            g[c] += 2.0 * rf * w[c] + 2.0 * rr * dw
            if j > 0:
                H[c, c - 2] -= 2.0 * rr
                H[c - 2, c - 2] += 2.0 * rr
                g[c - 2] -= 2.0 * rr * dw
    for c in range(nv):  # mirror the lower triangle
        for c2 in range(c):
            H[c2, c] = H[c, c2]
    return cost


@njit(cache=True, error_model="numpy")
def nmpc_scratch_size(n):
    """Scratch slots the NMPC needs after its state for ``n`` intervals."""
    nv = 2 * n
    return nv * nv + 6 * nv + (16 * nv + 80) + qp_scratch_size(nv) + EKF_SCRATCH + 16


@njit(cache=True, error_model="numpy")
def nmpc_solve(st, cp, q, x0, d, ref, k):
    """One solve at period ``st[NS_K]`` (reference row ``k``): shift, iterate, check.

    Returns True when the new plan was accepted.
    """
    n = int(cp[NP_N])
    nv = 2 * n
    kk = st[NS_K]
    c = min(q[F_MAX] - q[F_STATIC], q[F_STATIC] - q[F_MIN])
    sc = st[N_NMPC_STATE:]
    H = sc[0:nv * nv].reshape((nv, nv))
    o = nv * nv
    w, act, lb, ub = sc[o:o + nv], sc[o + nv:o + 2 * nv], sc[o + 2 * nv:o + 3 * nv], sc[
        o + 3 * nv:o + 4 * nv]
    g, rhs = sc[o + 4 * nv:o + 5 * nv], sc[o + 5 * nv:o + 6 * nv]
    o += 6 * nv
    gn_scratch = sc[o:o + 16 * nv + 80]
    o += 16 * nv + 80
    qp_scratch = sc[o:o + qp_scratch_size(nv)]
    wn = gn_scratch[:nv]  # free while the QP runs
    if st[NS_HAS_PLAN] > 0.0:
        shift = (kk - st[NS_KPLAN]) * cp[NP_H] / cp[NP_DT]
        for j in range(n):
            src = min(int(math.floor(j + shift + 1e-9)), n - 1)
            for i in range(2):
                w[2 * j + i] = st[NS_PLAN + 2 * src + i]
                act[2 * j + i] = st[NS_ACT + 2 * src + i]
    else:
        for j in range(n):
            for i in range(2):
                w[2 * j + i] = st[NS_WAPP + i]
                act[2 * j + i] = 0.0
    for i in range(nv):
        lb[i], ub[i] = -c, c
    w_last = st[NS_WAPP:NS_WAPP + 2]
    status = QP_OK
    qp_iters = 0
    for _ in range(int(cp[NP_ITERS])):
        cost = gn_qp(cp, q, x0, d, w_last, ref, k, w, H, g, gn_scratch)
        # In the absolute inputs: 0.5 w'Hw + (g - H w0)'w.
        for i in range(nv):
            s = g[i]
            for j in range(nv):
                s -= H[i, j] * w[j]
            rhs[i] = s
            wn[i] = w[i]
        status, its = box_qp(H, rhs, lb, ub, wn, act, int(cp[NP_QPMAX]), qp_scratch)
        qp_iters += its
        if status != QP_OK:
            break
        # Backtrack on the cost (the full step when it descends, as near the
        # optimum it does): a guard for solves far from the path.
        alpha = 1.0
        for _ in range(LINE_SEARCH_STEPS):
            for i in range(nv):
                rhs[i] = w[i] + alpha * (wn[i] - w[i])
            if plan_cost(cp, q, x0, d, w_last, ref, k, rhs, gn_scratch[nv:nv + 10]) <= cost:
                break
            alpha *= 0.5
        for i in range(nv):
            w[i] = rhs[i]
    ok = status == QP_OK
    if ok:
        for i in range(nv):
            if not math.isfinite(w[i]):
                ok = False
                status = -1
    st[NS_SOLVES] += 1.0
    st[NS_STATUS] = status
    st[NS_QPIT] = max(st[NS_QPIT], qp_iters)
    if not ok:
        st[NS_FAILED] += 1.0
        return False
    for i in range(nv):
        st[NS_PLAN + i] = w[i]
        st[NS_ACT + i] = act[i]
    st[NS_KPLAN] = kk
    st[NS_HAS_PLAN] = 1.0
    return True


@njit(cache=True, error_model="numpy")
def nmpc_reset(st, cp, x, y, psi, ref, k):
    """Estimate at rest at the pose, no plan, inputs at zero (forces at f_static)."""
    for i in range(N_NMPC_STATE):
        st[i] = 0.0
    st[NS_PSI_LAST] = st[NS_PSI_UNWRAP] = psi
    st[NS_PREV], st[NS_PREV + 1], st[NS_PREV + 2] = x, y, psi
    P = st[NS_P:NS_P + NZ * NZ].reshape((NZ, NZ))
    ekf_reset(st[NS_Z:NS_Z + NZ], P, x, y, psi)


@njit(cache=True, error_model="numpy")
def _forces(w1, w2, q, out):
    """Propeller forces of the inputs (eq. 6 as ``f_static -+ w``), clipped for rounding."""
    fs = q[F_STATIC]
    out[0], out[1], out[2], out[3] = fs - w1, fs + w1, fs + w2, fs - w2
    for i in range(4):
        out[i] = min(max(out[i], q[F_MIN]), q[F_MAX])


@njit(cache=True, error_model="numpy")
def nmpc_step(st, cp, q, x, y, psi, ref, k, out):
    """One control period: estimate, solve every ``resolve_every`` periods, apply the plan."""
    kk = int(st[NS_K])
    h = cp[NP_H]
    st[NS_PSI_UNWRAP] += wrap_angle(psi - st[NS_PSI_LAST])
    st[NS_PSI_LAST] = psi
    psi_c = st[NS_PSI_UNWRAP]
    sc = st[N_NMPC_STATE + nmpc_scratch_size(int(cp[NP_N])) - 16:]  # past the solve's
    x0, d, f = sc[0:6], sc[6:9], sc[9:13]
    d[0] = d[1] = d[2] = 0.0
    if cp[NP_EST] == EST_EKF:
        z = st[NS_Z:NS_Z + NZ]
        if kk > 0:
            _forces(st[NS_WAPP], st[NS_WAPP + 1], q, f)
            P = st[NS_P:NS_P + NZ * NZ].reshape((NZ, NZ))
            ekf_update(z, P, x, y, psi_c, f, q[A_ARM], cp[NP_MODEL:NP_MODEL + 6], h,
                       cp[NP_EKF_Q:NP_EKF_Q + NZ], cp[NP_EKF_R:NP_EKF_R + 3],
                       st[N_NMPC_STATE:])
        for i in range(6):
            x0[i] = z[i]
        for i in range(3):
            d[i] = z[6 + i]
    else:
        meas = (x, y, psi_c)
        for i in range(3):
            st[NS_RATE + i] = filtered_rate(st[NS_PREV + i], meas[i], st[NS_RATE + i], h,
                                            cp[NP_TF])
            st[NS_PREV + i] = meas[i]
        cs, sn = math.cos(psi_c), math.sin(psi_c)
        vx, vy = st[NS_RATE], st[NS_RATE + 1]
        x0[0], x0[1], x0[2] = x, y, psi_c
        x0[3], x0[4], x0[5] = cs * vx + sn * vy, -sn * vx + cs * vy, st[NS_RATE + 2]
    if kk % int(cp[NP_RESOLVE]) == 0:
        nmpc_solve(st, cp, q, x0, d, ref, k)
    w1 = w2 = 0.0
    if st[NS_HAS_PLAN] > 0.0:
        n = int(cp[NP_N])
        j = min(int((kk - st[NS_KPLAN]) * h / cp[NP_DT] + 1e-9), n - 1)
        w1, w2 = st[NS_PLAN + 2 * j], st[NS_PLAN + 2 * j + 1]
    st[NS_WAPP], st[NS_WAPP + 1] = w1, w2
    _forces(w1, w2, q, out)
    tu, tr = wrench_kernel(out, q[A_ARM])
    out[O_TAU_U_DEM], out[O_TAU_R_DEM], out[O_TAU_U], out[O_TAU_R] = tu, tr, tu, tr
    out[O_SCALE] = 1.0
    out[O_PSI_D] = np.nan
    st[NS_K] = kk + 1.0
