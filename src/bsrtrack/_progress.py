"""Progress bars (tqdm) and the one callback convention, ``progress(done, total)``.

`simulate`, `simulate_batch` and the experiments take ``progress``: None (quiet),
True (a tqdm bar on stderr) or any callable ``progress(done, total)``.  Bars
appear only for work that lasts more than two seconds (tqdm's ``delay``), so
quick runs stay quiet; ``TQDM_DISABLE=1`` silences them all.
"""

import contextlib
import sys

__all__ = ["bar", "callback", "note"]

DELAY = 2.0  # [s]: show a bar only for work that takes longer


def bar(total=None, desc="", unit="it", iterable=None, leave=True, initial=0, quiet=False):
    """A tqdm bar on stderr, shown once the work has lasted ``DELAY`` s.

    ``quiet`` turns it off; otherwise tqdm's own settings apply
    (``TQDM_DISABLE=1`` hides it): ``disable`` is never passed as False.
    """
    from tqdm import tqdm
    tty = hasattr(sys.stderr, "isatty") and sys.stderr.isatty()
    extra = {"disable": True} if quiet else {}
    return tqdm(iterable, total=total, desc=desc, unit=unit, file=sys.stderr, delay=DELAY,
                mininterval=0.5 if tty else 10.0, leave=leave, dynamic_ncols=True,
                initial=initial, **extra)


@contextlib.contextmanager
def callback(progress, total, desc="", unit="it"):
    """Yield a ``report(done, total)`` function for ``progress``, or None.

    ``progress`` True opens a bar (closed on exit); a callable is used as it
    is; None or False gives None.
    """
    if not progress:
        yield None
        return
    if progress is not True:
        yield progress
        return
    b = bar(total, desc, unit)

    def report(done, _total):
        b.update(done - b.n)
    try:
        yield report
    finally:
        b.close()


def note(text):
    """One line of status on stderr, above any bar."""
    from tqdm import tqdm
    tqdm.write(text, file=sys.stderr)


def kernels_cached(batch=False):
    """Whether the closed-loop kernel (and the batch kernel, if ``batch``) are in
    numba's on-disk cache.

    Reads numba's cache index (private API; if it changes we say "not cached",
    which costs one needless notice, never a silent compile).
    """
    from .kernels.batch import run_batch
    from .kernels.loop import run_closed_loop
    kernels = (run_closed_loop, run_batch) if batch else (run_closed_loop,)
    try:
        return all(bool(d._cache._cache_file._load_index()) for d in kernels)
    except Exception:  # noqa: BLE001 - any change in numba's internals
        return False


_noticed = False


def compile_notice(batch=False):
    """Say once that numba is compiling, only when the cache does not hold the kernels."""
    global _noticed
    if _noticed:
        return
    _noticed = True
    if not kernels_cached(batch):
        note("compiling the numba kernels (once after installing or upgrading bsrtrack; "
             "cached afterwards; 15-40 s)...")
