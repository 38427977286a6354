"""Dask clusters for sweeps and tuning: a local one by default, or an existing one.

Batches are run in worker *processes*, one batch at a time per process
(``_RUN_LOCK``), each on ``threads`` numba threads, so a worker started with
several threads never runs two parallel kernels at once and the cores are not
oversubscribed.  A local cluster has one single-threaded worker per core.
"""

import contextlib
import os
import sys
import threading

from ..errors import BsrtrackError

__all__ = ["open_client", "run_locked"]

_RUN_LOCK = threading.Lock()


def run_locked(fn, *args, **kwargs):
    """Call ``fn`` holding this process's batch lock (see module docstring)."""
    with _RUN_LOCK:
        return fn(*args, **kwargs)


def _import_distributed():
    try:
        import distributed
    except ImportError:
        raise BsrtrackError("sweeps and tuning need Dask distributed: "
                            "pip install \"bsrtrack[sweep]\"") from None
    return distributed


@contextlib.contextmanager
def open_client(scheduler=None, workers=None, dashboard=":8787", quiet=False, client=None,
                threads=1):
    """A `distributed.Client` on ``scheduler`` or on a new `LocalCluster`.

    Parameters
    ----------
    client : distributed.Client, optional
        Use this client as it is (and leave it open).
    scheduler : str, optional
        Address of a running scheduler, e.g. ``"tcp://host:8786"``.
    workers : int, optional
        Worker processes of the local cluster (default: one per core).
    dashboard : str
        Dashboard address of the local cluster (``":0"``: any free port).
    quiet : bool
        Do not print the dashboard address.
    threads : int
        Numba threads of each local worker process.
    """
    if client is not None:
        yield client
        return
    distributed = _import_distributed()
    import logging
    # Dask's own INFO lines (and the "bokeh not installed" warning) drown the progress bar.
    for name in ("distributed", "distributed.scheduler", "distributed.nanny",
                 "distributed.worker", "distributed.core", "distributed.http.proxy"):
        logging.getLogger(name).setLevel(logging.ERROR)
    if scheduler:
        try:
            client = distributed.Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise BsrtrackError(f"cannot reach the Dask scheduler at {scheduler} ({exc}); "
                                "give the address `dask scheduler` printed, "
                                "e.g. tcp://host:8786") from None
        cluster = None
    else:
        n = workers or os.cpu_count() or 1
        if n < 1:
            raise BsrtrackError(f"--workers must be >= 1, got {n}")
        import dask
        # Workers sized to their numba threads (no idle OpenMP pool spinning beside them),
        # without the statistical profiler (a stack sample every 10 ms).
        env = {"NUMBA_NUM_THREADS": str(threads), "OMP_NUM_THREADS": str(threads)}
        with dask.config.set({"distributed.worker.profile.enabled": False}):
            cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1,
                                               processes=True, dashboard_address=dashboard,
                                               env=env)
        client = distributed.Client(cluster)
    if not quiet:
        link = client.dashboard_link
        try:
            import bokeh  # noqa: F401  (the dashboard needs it)
            note = ""
        except ImportError:
            note = " (served once bokeh>=3.1 is installed)"
        print(f"Dask dashboard: {link}{note}", file=sys.stderr, flush=True)
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def total_threads(client):
    """Threads over all workers now connected (at least 1)."""
    return max(1, sum(client.nthreads().values()))
