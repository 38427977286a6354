"""The scenario reference, generated from the schema itself.

Every key a scenario file can hold is a field of a frozen dataclass that
`bsrtrack.scenario` builds from TOML.  This module walks those dataclasses
and writes one table per section: the key, its type, its default, its
meaning and unit (from the class's numpydoc ``Attributes``), and the valid
range that its ``__post_init__`` checks (read from the calls to the
`bsrtrack._validate` helpers).  The documentation site runs it at build
time (``docs/hooks.py``), so the reference is never kept by hand;
``tests/test_reference.py`` fails when a key is missing from it.
"""

import ast
import dataclasses
import inspect
import re
import textwrap
import typing

__all__ = ["scenario_keys", "scenario_reference"]

_HEADER = re.compile(r"^([A-Za-z_][\w, ]*?)\s*:\s*(.*)$")


def _attribute_docs(cls):
    """name -> description, from the numpydoc Attributes/Parameters sections of ``cls``'s MRO."""
    out = {}
    for klass in reversed(cls.__mro__):
        doc = inspect.cleandoc(klass.__dict__.get("__doc__") or "")
        lines = doc.splitlines()
        i, section = 0, None
        while i < len(lines):
            ln = lines[i]
            if i + 1 < len(lines) and re.fullmatch(r"-{3,}", lines[i + 1].strip()):
                section = ln.strip()
                i += 2
                continue
            m = _HEADER.match(ln) if section in ("Attributes", "Parameters") else None
            if m and not ln.startswith(" "):
                names = [n.strip() for n in m.group(1).split(",")]
                body = []
                i += 1
                while i < len(lines) and (lines[i].startswith(" ") or not lines[i].strip()):
                    body.append(lines[i].strip())
                    i += 1
                text = " ".join(b for b in body if b).strip()
                spec = m.group(2).strip()
                if not text and spec.startswith("{"):
                    text = f"One of {spec}."
                for n in names:
                    if text or n not in out:
                        out[n] = text
                continue
            i += 1
    # A field the Attributes leave out is often described in the summary: take the
    # sentence that names it in double backquotes.
    summary = " ".join(inspect.cleandoc(cls.__doc__ or "").split())
    sentences = re.split(r"(?<=\.)\s+(?=[A-Z`(])", summary)
    for f in dataclasses.fields(cls) if dataclasses.is_dataclass(cls) else ():
        if not out.get(f.name):
            hit = next((s for s in sentences
                        if re.search(rf"``[^`]*\b{re.escape(f.name)}\b[^`]*``", s)), "")
            out[f.name] = hit
    return out


_CHECKS = {"positive": "> 0", "nonnegative": ">= 0", "finite": "finite"}


def _value(node, env):
    """The value of a constant expression of the checks (``MAX_SEED``, ``tuple(YAW_MODES)``)."""
    try:
        return repr(eval(compile(ast.Expression(node), "<check>", "eval"), dict(env)))
    except Exception:  # not a constant expression: show it as written
        return ast.unparse(node)


def _range_docs(cls):
    """name -> valid range, from the `_validate` calls in the ``__post_init__`` of ``cls``'s MRO."""
    out = {}
    for klass in reversed(cls.__mro__):
        fn = klass.__dict__.get("__post_init__")
        if fn is None:
            continue
        env = vars(inspect.getmodule(klass))
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(fn)))
        except (OSError, TypeError, SyntaxError):
            continue
        for node in ast.walk(tree):
            if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)):
                continue
            args = node.args
            strs = [a.value for a in args[1:] if isinstance(a, ast.Constant)
                    and isinstance(a.value, str)]
            name = node.func.id
            if name in _CHECKS:
                for s in strs:
                    out.setdefault(s, []).append(_CHECKS[name])
            elif name == "integer" and len(args) >= 4 and strs:
                lo, hi = (_value(a, env) for a in args[2:4])
                out.setdefault(strs[0], []).append(f"integer in [{lo}, {hi}]")
            elif name == "choice" and len(args) >= 3 and strs:
                out.setdefault(strs[0], []).append(f"one of {_value(args[2], env)}")
            elif name == "length" and len(args) >= 3 and strs:
                out.setdefault(strs[0], []).append(f"{_value(args[2], env)} values")
    # "finite" adds nothing next to a bound that implies it.
    return {k: ", ".join(v for v in dict.fromkeys(vs) if not (v == "finite" and len(vs) > 1))
            for k, vs in out.items()}


def _type_name(tp):
    if tp in (float, int, str, bool):
        return tp.__name__
    if tp is tuple:
        return "list of numbers"
    args = typing.get_args(tp)
    if type(None) in args:
        return " or ".join("none" if a is type(None) else _type_name(a) for a in args)
    return getattr(tp, "__name__", str(tp))


def _default(cls, f):
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


def _fields(cls):
    hints = typing.get_type_hints(cls)
    return [(f, hints[f.name]) for f in dataclasses.fields(cls)
            if f.init and not f.name.startswith("_")]


def _section_rows(cls, prefix, rows):
    """Rows ``(key, type, default, range, meaning)`` of ``cls``; nested dataclasses recurse."""
    docs, ranges = _attribute_docs(cls), _range_docs(cls)
    for f, tp in _fields(cls):
        key = f"{prefix}.{f.name}" if prefix else f.name
        default = _default(cls, f)
        if dataclasses.is_dataclass(tp) or dataclasses.is_dataclass(default):
            _section_rows(tp if dataclasses.is_dataclass(tp) else type(default), key, rows)
            continue
        rows.append((key, _type_name(tp), default, ranges.get(f.name, ""),
                     docs.get(f.name, "")))
    return rows


def _sections():
    """(heading, table prefix, dataclass) of every section a scenario file can hold."""
    from .disturbances import Disturbance, ForceEvent
    from .model import BSRParams
    from .scenario import CONTROLLERS, InitialState, Scenario, SimulationConfig
    from .trajectories import TRAJECTORIES
    out = [("Top level", "", None), ("[simulation]", "simulation", SimulationConfig),
           ("[plant]", "plant", BSRParams), ("[model]", "model", BSRParams)]
    for f, tp in _fields(Scenario):
        if f.name in ("simulation", "plant", "model", "trajectory", "controller", "initial",
                      "disturbance") or not dataclasses.is_dataclass(tp):
            continue
        out.append((f"[{f.name}]", f.name, tp))
    out.append(("[disturbance]", "disturbance", Disturbance))
    out.append(("[[disturbance.events]]", "disturbance.events[]", ForceEvent))
    for kind, cls in TRAJECTORIES.items():
        out.append((f'[trajectory] kind = "{kind}"', "trajectory", cls))
    out.append(("[initial]", "initial", InitialState))
    for ctype, make in CONTROLLERS.items():
        out.append((f'[controller] type = "{ctype}"', "controller", make()))
    return out


def scenario_keys():
    """Every key of the schema as ``(heading, key)``, in the reference's order."""
    out = []
    for heading, prefix, cls in _sections():
        if cls is None:
            out += [(heading, k) for k in ("name", "description", "reading")]
            continue
        skip = ("events",) if prefix == "disturbance" else ()
        out += [(heading, r[0]) for r in _section_rows(cls, prefix, [])
                if r[0].split(".")[-1] not in skip]
    return out


def _fmt_default(v):
    if v is dataclasses.MISSING:
        return "(required)"
    if v is None:
        return "derived"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, tuple):
        return "[" + ", ".join(_fmt_default(x) for x in v) + "]"
    if isinstance(v, str):
        return f'"{v}"'
    return str(v)


def _cell(text):
    # Escape what Markdown would read as table cells or as reference links ("[x][m]").
    return text.replace("|", "\\|").replace("[", "\\[").replace("\n", " ")


def scenario_reference():
    """The scenario reference as Markdown (one table per section)."""
    from .scenario import Scenario
    top = _attribute_docs(Scenario)
    lines = ["# Scenario reference", "",
             "Every key a scenario file (TOML), a `--set KEY=VALUE` override or a "
             "`simulate_batch` override can set, with its type, its default (the paper's "
             "values where the paper gives one), the range the loader checks and its "
             "meaning and unit. Generated from the schema at build time. A key outside "
             "these tables, a value of the wrong type or one outside its range is refused "
             "with one line that names the key.", ""]
    for heading, prefix, cls in _sections():
        lines += [f"## `{heading}`", ""]
        if cls is not None:
            doc = inspect.cleandoc(cls.__doc__ or "").split("\n\n")[0].replace("\n", " ")
            lines += [doc.replace("[", "\\["), ""]  # "[[x, y], ...] [m]" is no link
        lines += ["| key | type | default | valid | meaning |", "|---|---|---|---|---|"]
        if cls is None:
            rows = [(k, "str", _default(Scenario, f), "", top.get(k, ""))
                    for f in dataclasses.fields(Scenario) for k in [f.name]
                    if k in ("name", "description", "reading")]
            rows[0] = (*rows[0][:3], "1-100 printable characters", rows[0][4])
        else:
            rows = [r for r in _section_rows(cls, prefix, [])
                    if not (prefix == "disturbance" and r[0] == "disturbance.events")]
        for key, tp, default, valid, meaning in rows:
            lines.append(f"| `{key}` | {tp} | `{_cell(_fmt_default(default))}` | "
                         f"{_cell(valid)} | {_cell(meaning)} |")
        lines.append("")
    return "\n".join(lines)
