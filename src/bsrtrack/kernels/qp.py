"""A small dense box-constrained QP solver: primal active set, Cholesky on the free set.

Solves ``min 0.5 w^T H w + g^T w`` subject to ``lb <= w <= ub`` for a
symmetric positive definite ``H`` (the Gauss-Newton Hessian of the NMPC,
``kernels.nmpc``).  Each iteration solves the equality-constrained problem
on the free variables (the others held at their bounds) by Cholesky; if the
step toward it leaves the box, it stops at the first bound it meets and adds
that variable to the active set; otherwise, if some active bound has a
multiplier of the wrong sign, it releases the most negative one; else the
point satisfies the KKT conditions and the solver stops.  Started from the
previous solve's active set (``act``), a real-time iteration usually needs
one or two iterations.
"""

import math

from numba import njit


@njit(cache=True, error_model="numpy")
def qp_scratch_size(n):
    """Scratch slots `box_qp` needs for ``n`` variables."""
    return n * n + 4 * n


#: Return status of `box_qp`.
QP_OK, QP_MAX_ITER, QP_NOT_PD, QP_NONFINITE = range(4)
QP_STATUS_NAMES = ("ok", "max_iter", "not_positive_definite", "nonfinite")


@njit(cache=True, error_model="numpy")
def _cholesky_solve(H, g, w, free, nf, L, rhs):
    """Solve ``H_FF w_F = -(g_F + H_FA w_A)`` into ``rhs[:nf]``; False if not PD."""
    n = H.shape[0]
    for a in range(nf):
        i = int(free[a])
        s = -g[i]
        for j in range(n):
            if w[n + j] != 0.0:  # w[n:] marks active variables (see box_qp)
                s -= H[i, j] * w[j]
        rhs[a] = s
    for a in range(nf):
        i = int(free[a])
        for b in range(a + 1):
            s = H[i, int(free[b])]
            for c in range(b):
                s -= L[a, c] * L[b, c]
            if a == b:
                if not s > 0.0:  # also catches NaN
                    return False
                L[a, a] = math.sqrt(s)
            else:
                L[a, b] = s / L[b, b]
    for a in range(nf):  # forward: L y = rhs
        s = rhs[a]
        for c in range(a):
            s -= L[a, c] * rhs[c]
        rhs[a] = s / L[a, a]
    for a in range(nf - 1, -1, -1):  # back: L^T x = y
        s = rhs[a]
        for c in range(a + 1, nf):
            s -= L[c, a] * rhs[c]
        rhs[a] = s / L[a, a]
    return True


@njit(cache=True, error_model="numpy")
def box_qp(H, g, lb, ub, w, act, max_iter, scratch):
    """Minimise ``0.5 w^T H w + g^T w`` over ``lb <= w <= ub``.

    Parameters
    ----------
    H : ndarray, shape (n, n)
        Symmetric positive definite (only the lower triangle of the free
        block is read by the factorisation; the products use all of it).
    g : ndarray, shape (n,)
    lb, ub : ndarray, shape (n,)
        Bounds, ``lb <= ub``.
    w : ndarray, shape (n,)
        Start on entry (clipped into the box), solution on exit.
    act : ndarray, shape (n,)
        Active set on entry (warm start) and exit: -1 at the lower bound,
        +1 at the upper, 0 free.
    max_iter : int
        Iteration cap (each iteration adds or releases one bound).
    scratch : ndarray, shape (>= n * n + 4 * n,)
        Work space (the solver allocates nothing: it runs inside the
        closed loop, compiled without the runtime's memory management).

    Returns
    -------
    (int, int)
        Status (``QP_OK``, ``QP_MAX_ITER``, ``QP_NOT_PD``, ``QP_NONFINITE``)
        and the iterations used.
    """
    n = H.shape[0]
    for i in range(n):
        if act[i] < 0:
            w[i] = lb[i]
        elif act[i] > 0:
            w[i] = ub[i]
        else:
            w[i] = min(max(w[i], lb[i]), ub[i])
    ww = scratch[:2 * n]  # values, then active flags (for _cholesky_solve)
    free = scratch[2 * n:3 * n]  # indices of the free variables (as floats)
    rhs = scratch[3 * n:4 * n]
    L = scratch[4 * n:4 * n + n * n].reshape((n, n))
    gscale = 1.0
    for i in range(n):
        gscale = max(gscale, abs(g[i]))
    tol = 1e-11 * gscale
    for it in range(max_iter):
        nf = 0
        for i in range(n):
            ww[i] = w[i]
            ww[n + i] = 1.0 if act[i] != 0 else 0.0
            if act[i] == 0:
                free[nf] = float(i)
                nf += 1
        if nf > 0:
            if not _cholesky_solve(H, g, ww, free, nf, L, rhs):
                return QP_NOT_PD, it + 1
            # Longest step toward the free minimiser that stays in the box.
            alpha, block = 1.0, -1
            for a in range(nf):
                i = int(free[a])
                d = rhs[a] - w[i]
                if not math.isfinite(d):
                    return QP_NONFINITE, it + 1
                if d > 0.0 and w[i] + d > ub[i]:
                    t = (ub[i] - w[i]) / d
                    if t < alpha:
                        alpha, block = t, i
                elif d < 0.0 and w[i] + d < lb[i]:
                    t = (lb[i] - w[i]) / d
                    if t < alpha:
                        alpha, block = t, i
            for a in range(nf):
                i = int(free[a])
                w[i] = w[i] + alpha * (rhs[a] - w[i]) if block >= 0 else rhs[a]
            if block >= 0:
                # Pin the blocking variable exactly on its bound.
                if abs(w[block] - ub[block]) <= abs(w[block] - lb[block]):
                    w[block], act[block] = ub[block], 1
                else:
                    w[block], act[block] = lb[block], -1
                for a in range(nf):  # rounding: keep the others inside
                    i = int(free[a])
                    w[i] = min(max(w[i], lb[i]), ub[i])
                continue
        # At the free minimiser: check the multipliers of the active bounds.
        worst, release = -tol, -1
        for i in range(n):
            if act[i] == 0:
                continue
            gi = g[i]
            for j in range(n):
                gi += H[i, j] * w[j]
            lam = gi if act[i] < 0 else -gi  # >= 0 at a KKT point
            if lam < worst:
                worst, release = lam, i
        if release < 0:
            return QP_OK, it + 1
        act[release] = 0
    return QP_MAX_ITER, max_iter
