"""Worker processes that never outlive the process that started them.

`process_pool` is a ``ProcessPoolExecutor`` (fork) whose workers ask the
kernel to kill them when their parent dies (Linux ``prctl(PR_SET_PDEATHSIG)``,
which covers a ``kill -9`` of the parent) and also watch their parent's pid
(other systems, and a parent that forked from a thread that has since
ended).  Leaving the ``with`` block by an exception (Ctrl-C, SIGTERM through
the CLI's handler) terminates the workers instead of waiting for them.
"""

import contextlib
import multiprocessing
import os
import signal
import sys
import threading
import time

__all__ = ["process_pool", "die_with_parent"]

_PR_SET_PDEATHSIG = 1


def _watch_parent(parent):
    while True:
        time.sleep(0.5)
        if os.getppid() != parent:
            os._exit(1)


def die_with_parent(parent):
    """In a child process: end when ``parent`` (its parent's pid) ends."""
    if sys.platform.startswith("linux"):
        import ctypes
        try:
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
        except (OSError, AttributeError):
            pass  # no prctl: the watcher below still ends us
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()


@contextlib.contextmanager
def process_pool(workers):
    """A fork ``ProcessPoolExecutor`` of ``workers`` processes tied to this one."""
    from concurrent.futures import ProcessPoolExecutor
    ctx = multiprocessing.get_context("fork")
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                               initializer=die_with_parent, initargs=(os.getpid(),))
    try:
        yield pool
    except BaseException:
        procs = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            p.terminate()
        for p in procs:
            p.join(timeout=5)
        raise
    pool.shutdown(wait=True)
