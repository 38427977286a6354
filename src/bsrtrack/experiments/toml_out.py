"""A scenario (nested dict) written back as TOML that `load_scenario` reads."""

import math

__all__ = ["to_toml"]


def _value(v, path):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"{path}: TOML has no place for {v!r} in a scenario")
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x, path) for x in v) + "]"
    raise TypeError(f"{path}: cannot write {type(v).__name__} as TOML")


def _is_table_list(v):
    return isinstance(v, (list, tuple)) and v and all(isinstance(x, dict) for x in v)


def _table(d, path, lines):
    scalars = {k: v for k, v in d.items()
               if v is not None and not isinstance(v, dict) and not _is_table_list(v)}
    for k, v in scalars.items():
        lines.append(f"{k} = {_value(v, f'{path}.{k}' if path else k)}")
    for k, v in d.items():
        sub = f"{path}.{k}" if path else k
        if isinstance(v, dict):
            lines += ["", f"[{sub}]"]
            _table(v, sub, lines)
        elif _is_table_list(v):
            for item in v:
                lines += ["", f"[[{sub}]]"]
                _table(item, sub, lines)


def to_toml(data, header=""):
    """TOML text of a nested dict (None values are left out).

    ``header`` becomes comment lines at the top.
    """
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    _table(data, "", lines)
    return "\n".join(lines).lstrip("\n") + "\n"
