"""The one way bsrtrack reads a configuration: scenarios and every spec file.

Scenarios, comparison specs, sweep and tune specs, the failsafe options of
`bsrtrack serve` and the options of the Gymnasium environments are all frozen
dataclasses built from plain data (TOML tables, ``--set KEY=VALUE``
overrides, keyword arguments) by `build`.  It gives every mistake the same
one line, naming the full key and what would be valid::

    unknown key sweep.colour; valid keys of sweep: chunk, first_seed, ...
    sweep.seeds must be an integer, got 2.5
    plant.m11 must be > 0, got -1.0

The dataclasses check their own invariants in ``__post_init__`` with the
helpers of `bsrtrack._validate`; `build` renames the class in their messages
to the key path as the user spelt it.
"""

import dataclasses
import functools
import tomllib
import typing
from pathlib import Path

import numpy as np

from ._validate import show
from .errors import ConfigError

__all__ = ["MAX_SEED", "build", "check_seed", "coerce", "parse_assignments", "parse_value",
           "read_toml", "read_toml_file", "schema"]

#: Largest seed: seeds are int64 in the kernels.
MAX_SEED = 2**63 - 1


def _number(value, path, what):
    try:
        return float(value)
    except OverflowError:
        raise ConfigError(f"{path} must be {what} within +-1.8e308, got {show(value)}") from None


def coerce(value, tp, path):
    """``value`` as type ``tp`` for key ``path``, or ConfigError naming the key.

    The one place where TOML values, ``--set`` overrides and
    `simulate_batch` overrides (numpy scalars and rows included) are given
    their type: ``"false"`` is not a boolean, 2.7 is not an integer.  An
    integer field takes an integral float (``2.0``); nothing else is rounded.
    """
    if isinstance(value, np.ndarray):
        value = value.tolist()
    elif isinstance(value, np.generic):
        value = value.item()
    if tp == tuple[str, ...]:  # a list of strings (``set = ["KEY=VALUE", ...]``)
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
            raise ConfigError(f"{path} must be a list of strings, got {show(value)}")
        return tuple(value)
    if tp is dict:  # a table of named entries, checked by its owner
        if not isinstance(value, dict):
            raise ConfigError(f"{path} must be a table, got {show(value)}")
        return value
    args = () if tp in (float, int, str, bool, tuple) else typing.get_args(tp)
    if type(None) in args:  # ``float | None``: None means "derived" (documented per field)
        if value is None:
            return None
        tp = next(a for a in args if a is not type(None))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{path} must be a number, got {show(value)}")
        return _number(value, path, "a number")
    if tp is int:
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{path} must be an integer, got {show(value)}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{path} must be a string, got {show(value)}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{path} must be true or false, got {show(value)}")
        return value
    if tp is tuple:
        def numbers(v):
            if isinstance(v, (np.ndarray, np.generic)):  # numpy inside a list (batch rows)
                v = v.tolist()
            if isinstance(v, (list, tuple)):
                return tuple(numbers(x) for x in v)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(f"{path} must be a list of numbers, got {show(value)}")
            return _number(v, path, "a list of numbers")
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{path} must be a list of numbers, got {show(value)}")
        return numbers(value)
    raise TypeError(tp)


@functools.cache
def schema(cls):
    """Type hints and public init fields of a dataclass (cached: batches build many)."""
    fields = {f.name for f in dataclasses.fields(cls) if f.init and not f.name.startswith("_")}
    return typing.get_type_hints(cls), fields


def build(cls, data, path="", special=None):
    """``cls(**data)``, every key and value checked, or one `ConfigError` naming the key.

    Parameters
    ----------
    cls : dataclass type
        A frozen dataclass whose fields (public, ``init=True``) are the valid keys.
    data : dict or cls
        The table (a built ``cls`` passes through unchanged).
    path : str
        The table's dotted key path in the file (``""`` at the top level).
    special : callable, optional
        ``special(cls, name, value, key)`` builds fields that need more than
        their type (tagged tables, arrays of tables); it returns
        ``NotImplemented`` for the others.

    Returns
    -------
    cls
    """
    if type(data) is cls:
        return data  # already built and validated (`ScenarioEditor`)
    if not isinstance(data, dict):
        raise ConfigError(f"{path or 'scenario'} must be a table, got {show(data)}")
    hints, fields = schema(cls)
    unknown = sorted(set(data) - fields, key=str)
    if unknown:
        raise ConfigError(
            f"unknown key {(path + '.' if path else '') + str(unknown[0])}; "
            f"valid keys{' of ' + path if path else ''}: {', '.join(sorted(fields))}")
    missing = [f.name for f in dataclasses.fields(cls) if f.name in fields and f.name not in data
               and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    if missing:
        raise ConfigError(f"{(path + '.' if path else '') + missing[0]} is required")
    kwargs = {}
    for name, value in data.items():
        key = f"{path}.{name}" if path else name
        tp = hints[name]
        built = NotImplemented
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            built = value  # an already validated section (`with_values`)
        elif special is not None:
            built = special(cls, name, value, key)
        if built is not NotImplemented:
            kwargs[name] = built
        elif dataclasses.is_dataclass(tp):
            kwargs[name] = build(tp, value, key, special)
        else:
            kwargs[name] = coerce(value, tp, key)
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        # Name the section as it is spelt in the file.
        msg = str(exc)
        prefix = cls.__name__ + "."
        if path and msg.startswith(prefix):
            msg = f"{path}.{msg[len(prefix):]}"
        raise ConfigError(msg) from None


def check_seed(seed, name="seed"):
    """``seed`` as an int in [0, `MAX_SEED`], or one `ConfigError` naming ``name``."""
    if isinstance(seed, np.integer):
        seed = int(seed)
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
        raise ConfigError(f"{name} must be an integer from 0 to {MAX_SEED}, got {show(seed)}")
    return seed


def read_toml(text, source):
    """Parsed TOML, or one `ConfigError` saying where the syntax breaks."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: malformed TOML: {exc}") from None


def read_toml_file(path, what):
    """A TOML file's tables, or one `ConfigError` naming the file and what is wrong.

    ``what`` names the kind of file in the messages (``"sweep spec"``).  A
    missing path, a folder or another non-file, unreadable or non-UTF-8
    bytes and malformed TOML are each refused with their own line; a UTF-8
    byte-order mark is accepted (editors on Windows write one).
    """
    path = Path(path)
    if not path.exists():
        raise ConfigError(f"{what} {show(str(path))} does not exist")
    if not path.is_file():
        raise ConfigError(f"{what} {show(str(path))} is not a regular file")
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{what} {show(str(path))} is not UTF-8 text (byte {exc.start}); "
                          "save it as UTF-8 TOML") from None
    except OSError as exc:
        raise ConfigError(f"cannot read {what} {show(str(path))}: {exc.strerror}") from None
    return read_toml(text, str(path))


def parse_value(text):
    """An override value: TOML syntax (numbers, strings, lists, booleans),
    or a bare word taken as a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_assignments(items, option):
    """``["KEY=VALUE", ...]`` as a dict of parsed values (`parse_value`).

    ``option`` names the command-line option in the message for an item
    without ``=`` (``"--failsafe"``).
    """
    out = {}
    for item in items or ():
        key, sep, value = str(item).partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"{option} {item!r} must look like KEY=VALUE")
        out[key.strip()] = parse_value(value.strip())
    return out
