"""The import graph of ``src/bsrtrack`` against the layer table of docs/architecture.md."""

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "src" / "bsrtrack"
DOC = ROOT / "docs" / "architecture.md"


def _layers():
    text = DOC.read_text(encoding="utf-8")
    block = text.split("<!-- layers")[1].split("<!-- /layers -->")[0]
    rows = [ln for ln in block.splitlines() if ln.startswith("| ") and "`" in ln]
    return [(row.split("|")[1].strip(), re.findall(r"`([\w.]+)`", row.split("|")[2]))
            for row in rows]


def _modules():
    out = {}
    for p in PKG.rglob("*.py"):
        parts = list(p.relative_to(PKG.parent).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        if is_pkg:
            parts = parts[:-1]
        out[".".join(parts)] = (p, is_pkg)
    return out


def _imports(mods):
    """module -> set of bsrtrack modules it imports (anywhere in its source)."""
    graph = {}
    for name, (path, is_pkg) in mods.items():
        pkg = name if is_pkg else name.rsplit(".", 1)[0]
        targets = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                    tgt = ".".join(base + ([node.module] if node.module else []))
                else:
                    tgt = node.module or ""
                if not tgt.startswith("bsrtrack"):
                    continue
                subs = [f"{tgt}.{a.name}" for a in node.names if f"{tgt}.{a.name}" in mods]
                targets.update(subs if len(subs) == len(node.names) else [tgt, *subs])
            elif isinstance(node, ast.Import):
                targets.update(a.name for a in node.names if a.name.startswith("bsrtrack"))
        targets.discard(name)
        graph[name] = targets
    return graph


def _layer_of(module, layers):
    for i, (_, names) in enumerate(layers):
        for n in names:
            if module == n or (n != "bsrtrack" and module.startswith(n + ".")):
                return i
    return None


def test_every_module_has_a_layer():
    layers = _layers()
    assert len(layers) >= 6
    missing = [m for m in _modules() if _layer_of(m, layers) is None]
    assert not missing, f"modules in no layer of docs/architecture.md: {missing}"


def _violations(graph, layers):
    bad = []
    for src, targets in graph.items():
        for tgt in targets:
            a, b = _layer_of(src, layers), _layer_of(tgt, layers)
            if a is None:
                bad.append(f"{src} is in no layer")
            elif b is not None and b > a:
                bad.append(f"{src} ({layers[a][0]}) imports {tgt} ({layers[b][0]})")
    return sorted(bad)


def _cycles(graph):
    # A package's __init__ re-exporting its own submodules is not a cycle of the design.
    graph = {m: {t for t in ts if not t.startswith(m + ".")} for m, ts in graph.items()}
    state, cycles = {}, []

    def visit(m, stack):
        state[m] = 1
        stack.append(m)
        for t in sorted(graph.get(m, ())):
            if state.get(t) == 1:
                cycles.append(" -> ".join(stack[stack.index(t):] + [t]))
            elif t not in state:
                visit(t, stack)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [])
    return cycles


def test_no_import_runs_against_the_layers():
    bad = _violations(_imports(_modules()), _layers())
    assert not bad, "imports against the layer table:\n" + "\n".join(bad)


def test_no_import_cycle():
    cycles = _cycles(_imports(_modules()))
    assert not cycles, "import cycles:\n" + "\n".join(cycles)


def test_the_checks_can_fail():
    """A planted upward import and a planted cycle are both seen."""
    layers = _layers()
    graph = _imports(_modules())
    assert "bsrtrack.kernels.loop" in graph["bsrtrack.simulation"]  # lazy and top-level alike
    planted = {**graph, "bsrtrack.simulation": graph["bsrtrack.simulation"] | {"bsrtrack.cli"}}
    assert _violations(planted, layers) == [
        "bsrtrack.simulation (engine) imports bsrtrack.cli (presentation)"]
    planted["bsrtrack.cli"] = graph["bsrtrack.cli"] | {"bsrtrack.simulation"}
    assert any("bsrtrack.simulation -> bsrtrack.cli" in c or "bsrtrack.cli -> bsrtrack.simulation"
               in c for c in _cycles(planted))


def test_layout_names_every_module():
    block = DOC.read_text(encoding="utf-8").split("<!-- layout -->")[1].split("<!-- /layout -->")[0]
    named = set(re.findall(r"([\w]+\.py)\b", block))
    files = {p.name for p in PKG.rglob("*.py") if p.name != "__init__.py"}
    assert files - named == set(), f"modules the Layout of docs/architecture.md leaves out: " \
                                   f"{sorted(files - named)}"
    assert named - files == set(), f"the Layout names files that do not exist: " \
                                   f"{sorted(named - files)}"
