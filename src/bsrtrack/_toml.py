"""A small TOML writer for scenario dicts (the standard library only reads TOML).

Covers what `Scenario.to_dict` holds: strings, booleans, integers, floats
(``repr``, so they read back bit for bit; ``inf`` and ``nan`` included),
nested lists, tables and arrays of tables.  ``None`` values are left out
(TOML has no null; the field then takes its default).
"""

import math
import re

__all__ = ["dumps"]

_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k):
    return k if _BARE.match(k) else _string(k)


def _string(s):
    out = []
    for ch in s:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\t":
            out.append("\\t")
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return repr(v)  # shortest repr: reads back to the same double; "inf", "1e-05"
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} {v!r} as TOML")


def _is_table_array(v):
    return isinstance(v, (list, tuple)) and len(v) > 0 and all(isinstance(x, dict) for x in v)


def _table(data, prefix, lines):
    subtables = []
    for k, v in data.items():
        if v is None:
            continue
        if isinstance(v, dict) or _is_table_array(v):
            subtables.append((k, v))
        else:
            lines.append(f"{_key(k)} = {_value(v)}")
    for k, v in subtables:
        name = f"{prefix}.{_key(k)}" if prefix else _key(k)
        if isinstance(v, dict):
            lines += ["", f"[{name}]"]
            _table(v, name, lines)
        else:
            for item in v:
                lines += ["", f"[[{name}]]"]
                _table(item, name, lines)


def dumps(data):
    """``data`` (a nested dict) as TOML text."""
    lines = []
    _table(data, "", lines)
    return "\n".join(lines).lstrip("\n") + "\n"
