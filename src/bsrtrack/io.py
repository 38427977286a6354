"""Atomic result writing: temp file in the same folder, then rename."""

import json
import os
import tempfile
from pathlib import Path

from .errors import BsrtrackError

__all__ = ["atomic_write_text", "atomic_write_json", "atomic_savefig", "atomic_write_parquet",
           "prepare_out_dir"]


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _atomic(path, write):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual mode
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path, text):
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    _atomic(path, lambda fh: fh.write(text.encode("utf-8")))


def atomic_write_json(path, obj):
    """Write ``obj`` as indented JSON to ``path`` atomically."""
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")


def atomic_savefig(fig, path, **kwargs):
    """Save a matplotlib figure to ``path`` atomically (format from the suffix)."""
    fmt = Path(path).suffix.lstrip(".") or "png"
    _atomic(path, lambda fh: fig.savefig(fh, format=fmt, **kwargs))


def prepare_out_dir(out, overwrite, marker):
    """Create ``out``; refuse to reuse one that already holds ``marker``.

    Raises BsrtrackError (one line, for the CLI) unless ``overwrite``.
    """
    out = Path(out)
    if (out / marker).exists() and not overwrite:
        raise BsrtrackError(
            f"{out} already holds results ({marker}); pass --overwrite or choose "
            "another --out")
    if out.exists() and not out.is_dir():
        raise BsrtrackError(f"--out {out} exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    return out


def atomic_write_parquet(path, table):
    """Write a `pyarrow.Table` to ``path`` as Parquet, atomically."""
    import pyarrow.parquet as pq
    _atomic(path, lambda fh: pq.write_table(table, fh))
