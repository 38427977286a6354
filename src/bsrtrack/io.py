"""Results folders written as a whole, and atomic file writes.

`results_dir` gives a command a fresh *staging* folder beside its target and,
when the command finishes, moves the staging folder into place in one step.
A reader therefore sees either the complete previous results or the complete
new ones, never a mix, whatever moment the writer is killed at (kill -9
included).  A lock (``fcntl.flock`` on ``.NAME.lock`` beside the folder)
refuses a second writer to the same folder while the first is alive; the
kernel releases it when the holder dies, and the next writer removes what a
killed one left behind (``.NAME.staging-PID`` and ``.NAME.old-PID``).

Without ``--out``, each run gets a folder of its own,
``bsrtrack-results/LABEL/<UTC timestamp>/``, and ``bsrtrack-results/LABEL/latest``
links to the newest one.
"""

import contextlib
import errno
import json
import math
import os
import re
import shutil
import sys
import tempfile
from datetime import UTC, datetime
from pathlib import Path

from .errors import BsrtrackError

__all__ = ["atomic_write_text", "atomic_write_json", "atomic_savefig", "atomic_write_parquet",
           "results_dir", "strict_json", "json_dumps", "json_loads", "read_json", "restore_nonfinite",
           "NONFINITE_KEY",
           "folder_label", "provenance", "DEFAULT_ROOT", "RESULT_MARKERS"]

#: Where results go without ``--out``.
DEFAULT_ROOT = "bsrtrack-results"
#: Files that mark a folder as bsrtrack results (new and earlier versions).
RESULT_MARKERS = ("provenance.json", "summary.json", "compare.csv", "adrc_plus.json")
_TIMESTAMP = "%Y-%m-%dT%H-%M-%S"
#: Errors of the file system a user can act on (full, read-only, not a folder...).
_USER_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM,
                errno.ENOTDIR, errno.EISDIR, errno.EEXIST, errno.EFBIG, errno.ENAMETOOLONG,
                errno.ENOENT}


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


#: Key of the list that says which values of a JSON document are not finite.
NONFINITE_KEY = "nonfinite"
_NONFINITE_TEXT = {"NaN": math.nan, "Infinity": math.inf, "-Infinity": -math.inf}


def _pointer_token(key):
    return str(key).replace("~", "~0").replace("/", "~1")


def strict_json(obj, default=None):
    """``obj`` as plain JSON values, with its non-finite numbers as ``null``.

    JSON has no NaN or infinity (RFC 8259), and ``jq``, JavaScript's
    ``JSON.parse`` and Foxglove reject Python's bare ``NaN``.  Every JSON file
    and message bsrtrack writes therefore holds, in place of a non-finite
    number, ``null``, and lists it in the top-level object under ``"nonfinite"``
    as ``"POINTER=VALUE"``: an RFC 6901 JSON Pointer to the value and one of
    ``NaN``, ``Infinity``, ``-Infinity``, e.g. ``"/metrics/ed_ss=NaN"``.
    A ``null`` not listed there is a value that is absent (Python's None).
    The key appears only when some value is not finite; a field keeps its one
    JSON type (number), and `json_loads` restores the exact float.

    numpy scalars and arrays become numbers, booleans and lists; tuples
    become lists.  ``default`` (as in `json.dumps`) converts other objects.

    Parameters
    ----------
    obj : dict
        The document (its top level must be an object where any value is not
        finite, so the list has a place).
    default : callable or None

    Returns
    -------
    dict or list or scalar
    """
    found = []
    path = []  # the keys down to the value being converted (joined only when needed)

    def pointer():
        return "".join(f"/{_pointer_token(k)}" for k in path)

    def walk(v):
        if isinstance(v, bool) or v is None or isinstance(v, (str, int)):
            return v
        if isinstance(v, float):
            if math.isfinite(v):
                return v
            text = "NaN" if math.isnan(v) else ("Infinity" if v > 0 else "-Infinity")
            found.append(f"{pointer()}={text}")
            return None
        if isinstance(v, dict):
            out = {}
            for k, x in v.items():
                path.append(k)
                out[str(k)] = walk(x)
                path.pop()
            return out
        if isinstance(v, (list, tuple)):
            out = []
            for i, x in enumerate(v):
                path.append(i)
                out.append(walk(x))
                path.pop()
            return out
        if hasattr(v, "tolist"):  # numpy arrays and scalars
            return walk(v.tolist())
        if default is not None:
            return walk(default(v))
        raise TypeError(f"{type(v).__name__} is not JSON serialisable (at {pointer() or '/'})")

    out = walk(obj)
    if found:
        if not isinstance(out, dict):
            raise ValueError("a JSON document with non-finite values must be an object")
        if NONFINITE_KEY in out:
            raise ValueError(f"the document already has a {NONFINITE_KEY!r} key")
        out[NONFINITE_KEY] = found
    return out


def json_dumps(obj, indent=2, default=None, separators=None):
    """``obj`` as strict JSON text (see `strict_json`); never writes NaN or Infinity."""
    def plain(v):  # numpy values; other objects through ``default``
        if hasattr(v, "tolist"):
            return v.tolist()
        if default is not None:
            return default(v)
        raise TypeError(f"{type(v).__name__} is not JSON serialisable")
    try:  # the common case, every number finite: one pass in json's C encoder
        return json.dumps(obj, indent=indent, allow_nan=False, separators=separators,
                          default=plain)
    except ValueError:  # a non-finite number somewhere (or a value json refuses)
        return json.dumps(strict_json(obj, default), indent=indent, allow_nan=False,
                          separators=separators)


def restore_nonfinite(doc):
    """Inverse of `strict_json`: put back the values its ``"nonfinite"`` list names."""
    if not isinstance(doc, dict) or not isinstance(doc.get(NONFINITE_KEY), list):
        return doc
    for entry in doc.pop(NONFINITE_KEY):
        pointer, _, text = str(entry).rpartition("=")
        if text not in _NONFINITE_TEXT or not pointer.startswith("/"):
            raise ValueError(f"malformed {NONFINITE_KEY!r} entry {entry!r}")
        tokens = [t.replace("~1", "/").replace("~0", "~") for t in pointer[1:].split("/")]
        node = doc
        for t in tokens[:-1]:
            node = node[int(t)] if isinstance(node, list) else node[t]
        last = tokens[-1]
        if isinstance(node, list):
            node[int(last)] = _NONFINITE_TEXT[text]
        else:
            node[last] = _NONFINITE_TEXT[text]
    return doc


def json_loads(text):
    """Read strict JSON written by `json_dumps`, restoring its non-finite values.

    Bare ``NaN``/``Infinity`` of files from earlier versions are read as floats.
    """
    return restore_nonfinite(json.loads(text))


def read_json(path):
    """`json_loads` of a file; a missing or malformed file is one `BsrtrackError` line."""
    path = Path(path)
    try:
        return json_loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, LookupError, TypeError) as exc:
        raise BsrtrackError(f"cannot read {path}: {exc}") from None


def atomic_write_json(path, obj, default=None):
    """Write ``obj`` as indented strict JSON (`json_dumps`) to ``path`` atomically."""
    atomic_write_text(path, json_dumps(obj, indent=2, default=default) + "\n")


def atomic_savefig(fig, path, **kwargs):
    """Save a matplotlib figure to ``path`` atomically (format from the suffix)."""
    fmt = Path(path).suffix.lstrip(".") or "png"
    _atomic(path, lambda fh: fig.savefig(fh, format=fmt, **kwargs))


def folder_label(name):
    """A scenario or experiment name as one safe folder name (a label, never a path).

    Anything but letters, digits, ``.``, ``_`` and ``-`` becomes ``-``; leading
    and trailing dots and dashes go, so ``"../../x"`` is ``"x"``.
    """
    label = re.sub(r"[^A-Za-z0-9._-]+", "-", str(name)).strip(".-")[:100]
    return label or "scenario"


def _describe(exc, path):
    blocker = next((p for p in [path, *path.parents] if p.exists() and not p.is_dir()), None)
    if blocker is not None and exc.errno in (errno.ENOTDIR, errno.EEXIST):
        return f"cannot write results to {path}: {blocker} is a file, not a folder"
    return f"cannot write results to {path}: {exc.strerror or exc}"


@contextlib.contextmanager
def _user_os_errors(path):
    """OSErrors a user can fix (full disk, read-only, a file in the way) as one line."""
    try:
        yield
    except OSError as exc:
        if exc.errno in _USER_ERRNOS:
            raise BsrtrackError(_describe(exc, Path(path))) from None
        raise


def _holds_results(folder):
    return any((folder / m).exists() for m in RESULT_MARKERS)


class _Lock:
    """``flock`` on ``.NAME.lock`` beside ``target``; released when the holder dies.

    The holder removes the file when it is done; a writer that locked a file
    someone removed meanwhile (its inode is no longer the path's) tries again.
    """

    def __init__(self, target):
        self.path = target.parent / f".{target.name}.lock"
        self.fd = None

    def acquire(self):
        """Take the lock; returns None, or the holder's pid (text) if it is taken."""
        import fcntl
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666 & ~_umask())
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
                os.close(fd)
                return holder
            try:
                current = os.stat(self.path).st_ino
            except FileNotFoundError:
                current = None
            if current == os.fstat(fd).st_ino:
                break
            os.close(fd)  # the previous holder removed this file: lock the new one
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self.fd = fd
        return None

    def release(self):
        if self.fd is not None:
            self.path.unlink(missing_ok=True)  # still holding it: nobody else can be inside
            os.close(self.fd)
            self.fd = None


@contextlib.contextmanager
def writer_lock(folder):
    """Hold the writer's lock of a folder written in place (a resumable sweep or tune).

    The same lock as `results_dir` (``.NAME.lock`` beside the folder, released
    when the holder dies): a second writer is refused with one line naming the
    holder's pid, instead of both running to the end and removing each other's
    temporary files.
    """
    target = Path(folder).absolute()
    lock = _take_lock(target, folder)
    try:
        yield target
    finally:
        lock.release()


def _take_lock(target, shown):
    """The writer's `_Lock` of ``target``, or one line naming the process that holds it."""
    with _user_os_errors(target):
        target.parent.mkdir(parents=True, exist_ok=True)
        lock = _Lock(target)
        holder = lock.acquire()
    if holder is not None:
        raise BsrtrackError(f"another bsrtrack process (pid {holder}) is writing {shown}; "
                            "wait for it to finish or choose another --out")
    return lock


def _check_target(target, overwrite):
    here = Path.cwd().resolve()
    if target.resolve() == here or target.resolve() in here.parents:
        # The folder is replaced as a whole by a rename, which the one you are in refuses.
        raise BsrtrackError(f"--out {target} is the folder you are in (or holds it); a "
                            "results folder is replaced as a whole: choose another --out")
    if target.exists() and not target.is_dir():
        raise BsrtrackError(f"--out {target} is a file; give a folder")
    if target.is_dir() and any(target.iterdir()):
        if not _holds_results(target):
            raise BsrtrackError(f"--out {target} holds files bsrtrack did not write; "
                                "choose an empty or new folder")
        if not overwrite:
            raise BsrtrackError(f"{target} already holds results; pass --overwrite to "
                                "replace them or choose another --out")


def _clean_leftovers(target):
    """Remove what a killed writer left beside ``target`` (call under its lock)."""
    for old in target.parent.glob(f".{target.name}.old-*"):
        if not target.exists():
            os.rename(old, target)  # killed between the two renames of the fallback swap
        else:
            shutil.rmtree(old, ignore_errors=True)
    for stale in target.parent.glob(f".{target.name}.staging-*"):
        shutil.rmtree(stale, ignore_errors=True)


_RENAME_EXCHANGE = 2


def _exchange(a, b):
    """Swap two paths atomically (Linux renameat2); False where unsupported."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes
    libc = ctypes.CDLL(None, use_errno=True)
    fn = getattr(libc, "renameat2", None)
    if fn is None:
        return False
    at_fdcwd = -100
    if fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP):
        return False  # a file system without RENAME_EXCHANGE
    raise OSError(err, os.strerror(err), str(b))


def _commit(staging, target):
    """Put ``staging`` in place of ``target`` in one step."""
    if not target.exists():
        os.rename(staging, target)
        return
    if not any(target.iterdir()):
        os.rename(staging, target)  # onto an empty folder: atomic replace
        return
    if _exchange(staging, target):
        shutil.rmtree(staging)  # now holds the previous results
        return
    old = target.parent / f".{target.name}.old-{os.getpid()}"
    os.rename(target, old)  # a kill here is undone by the next writer (_clean_leftovers)
    os.rename(staging, target)
    shutil.rmtree(old)


def _clean_root(root):
    """Remove what killed runs left under ``root`` (default folders are never reused,
    so their own next run would not find it): every staging folder whose target's
    lock is free."""
    for stale in root.glob(".*.staging-*"):
        name = stale.name[1:].rsplit(".staging-", 1)[0]
        lock = _Lock(root / name)
        if lock.acquire() is None:
            try:
                _clean_leftovers(root / name)
            finally:
                lock.release()


def _claim_timestamped(root):
    """Lock a new folder name under ``root``: the UTC time, then -2, -3... if taken."""
    _clean_root(root)
    stamp = datetime.now(UTC).strftime(_TIMESTAMP)
    for i in range(1, 1000):
        target = root / (stamp if i == 1 else f"{stamp}-{i}")
        if target.exists():
            continue
        lock = _Lock(target)
        if lock.acquire() is None:
            if not target.exists():
                return target, lock
            lock.release()  # another run finished this name meanwhile
    raise BsrtrackError(f"cannot find a free folder name under {root}")


def _link_latest(root, target):
    link = root / "latest"
    tmp = root / f".latest.{os.getpid()}"
    try:
        tmp.unlink(missing_ok=True)
        os.symlink(target.name, tmp)
        os.replace(tmp, link)
    except OSError:
        tmp.unlink(missing_ok=True)  # no symlinks here (some file systems): skip the link


@contextlib.contextmanager
def results_dir(out=None, *, label, overwrite=False):
    """Stage a results folder and move it into place when the block ends.

    Parameters
    ----------
    out : path or None
        Target folder.  None: ``bsrtrack-results/LABEL/<UTC timestamp>/``,
        with ``bsrtrack-results/LABEL/latest`` linked to it afterwards.
    label : str
        Name of the default folder (passed through `folder_label`).
    overwrite : bool
        Replace a folder that holds results, as a whole.  A folder holding
        files that are not bsrtrack results is never replaced.

    Yields
    ------
    pathlib.Path
        The staging folder to write into.  If the block raises, the staging
        folder is removed and the target is left as it was.

    Raises
    ------
    BsrtrackError
        One line: results exist and no ``overwrite``; another process is
        writing the folder; the folder cannot be written (read-only, full,
        a file in the way).
    """
    root = None
    if out is None:
        root = Path(DEFAULT_ROOT) / folder_label(label)
        with _user_os_errors(root):
            root.mkdir(parents=True, exist_ok=True)
            target, lock = _claim_timestamped(root)
    else:
        target = Path(out)
        if target.is_symlink():  # e.g. a `latest` link: write the folder it names
            target = target.resolve()
        _check_target(target, overwrite)
        lock = _take_lock(target, out)
    try:
        with _user_os_errors(target):
            _clean_leftovers(target)
        if out is not None:
            _check_target(target, overwrite)  # again: a writer may have finished meanwhile
        with _user_os_errors(target):
            staging = target.parent / f".{target.name}.staging-{os.getpid()}"
            staging.mkdir()
        try:
            with _user_os_errors(target):
                yield staging
                if signal_received is not None:
                    # The signal's exception was swallowed (Python drops one raised
                    # inside a finalizer): an interrupted run still publishes nothing.
                    raise SystemExit(128 + signal_received)
                _commit(staging, target)
        except BaseException:
            shutil.rmtree(staging, ignore_errors=True)
            raise
        if root is not None:
            _link_latest(root, target)
    finally:
        lock.release()


#: SIGINT or SIGTERM received by the CLI (None: none); checked before a folder is published.
signal_received = None

#: The command line `provenance` records; set by the CLI (None: ``sys.argv``).
command_line = None


def provenance(kind, status, seeds=None, **extra):
    """What produced a results folder: versions, command line, seeds, status."""
    import platform

    import numba
    import numpy

    from ._version import __version__
    return {
        "kind": kind,
        "status": status,
        "seeds": seeds,
        "bsrtrack": __version__,
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "numba": numba.__version__,
        "platform": platform.platform(),
        "command": list(command_line or [Path(sys.argv[0]).name, *sys.argv[1:]]),
        "cwd": os.getcwd(),
        "finished_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        **extra,
    }


def atomic_write_parquet(path, table):
    """Write a `pyarrow.Table` to ``path`` as Parquet, atomically."""
    import pyarrow.parquet as pq
    _atomic(path, lambda fh: pq.write_table(table, fh))
