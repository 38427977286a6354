"""How much memory the machine has free, for the checks made before a large allocation."""

import os

__all__ = ["free_bytes", "gib"]


def free_bytes():
    """Free physical memory [bytes] (``SC_AVPHYS_PAGES``; 64 GiB where unknown).

    Free, not "available": page cache the kernel could drop is not counted,
    so a check against it errs on the side of refusing.
    """
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return 64 << 30


def gib(n):
    """``n`` bytes for a message: "1.2 GiB", or "7.0 MiB" below 1 GiB."""
    return f"{n / 2**30:.1f} GiB" if n >= 2**30 else f"{n / 2**20:.1f} MiB"
