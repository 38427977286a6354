"""Many closed-loop runs on all cores: ``run_closed_loop`` under ``prange``."""

from numba import njit, prange

from .loop import run_closed_loop


@njit(parallel=True, cache=True, error_model="numpy")
def run_batch(x0s, plants, qs, dps, cams, aps, ref, cps, sp, seeds, recs, mets, outcomes):
    """Run ``len(seeds)`` independent closed loops in parallel.

    Row ``i`` of each 2-D input is run ``i``'s vector (see ``run_closed_loop``);
    the reference table ``ref`` and ``sp`` are shared.  ``recs`` has shape
    (n, n_rec, N_TRACE) (n_rec = 0 for metrics only), ``mets`` (n, N_MET) and
    ``outcomes`` (n,) receive the results (``loop.OUTCOME_*``).  Each run depends only on its own row,
    so results do not depend on the number of threads or on how runs are
    split between calls.
    """
    for i in prange(seeds.shape[0]):
        outcomes[i] = run_closed_loop(x0s[i], plants[i], qs[i], dps[i], cams[i], aps[i], ref, cps[i],
                                     sp, seeds[i], recs[i], mets[i])
