"""The package's layers, read from the source with :mod:`ast` (imports inside functions count).

No import cycle between modules of evsumo; ``evsumo/engine/`` names no travel model; no module
reads a ``_private`` attribute of an object it does not own (``self``/``cls``).
"""

from __future__ import annotations

import ast
import functools
import re
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "evsumo"
#: underscore names that are public API of the standard library (namedtuple's methods, ...)
PUBLIC_UNDERSCORE = {"_replace", "_asdict", "_fields", "_make", "_exit", "_getframe"}


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


@functools.cache
def sources() -> dict[str, ast.Module]:
    return {module_name(p): ast.parse(p.read_text(), str(p)) for p in PACKAGE.rglob("*.py")}


def imported_modules(name: str, tree: ast.Module, known: set[str]) -> set[str]:
    """The evsumo modules ``name`` imports anywhere in its source."""
    package = name if (PACKAGE.parent / name.replace(".", "/") / "__init__.py").exists() \
        else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name in known)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                base = f"{anchor}.{base}" if base else anchor
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                if sub in known:
                    out.add(sub)
                elif base in known:
                    out.add(base)
    # importing a.b.c first runs the packages a.b's __init__: an edge too (not to name's own)
    for target in list(out):
        parts = target.split(".")
        for i in range(2, len(parts)):
            parent = ".".join(parts[:i])
            if parent in known and not (name == parent or name.startswith(parent + ".")):
                out.add(parent)
    out.discard(name)
    return out


def import_graph() -> dict[str, set[str]]:
    """Module -> the evsumo modules it imports."""
    trees = sources()
    return {name: imported_modules(name, tree, set(trees)) for name, tree in trees.items()}


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The groups of modules that import each other, directly or through others."""
    reach = {}
    for start in graph:
        seen, todo = set(), [start]
        while todo:
            for dep in graph[todo.pop()] - seen:
                seen.add(dep)
                todo.append(dep)
        reach[start] = seen
    groups = {tuple(sorted(m for m in reach[a] if a in reach[m])) for a in graph}
    return sorted(list(g) for g in groups if g)


def test_the_graph_sees_imports_inside_functions():
    graph = import_graph()
    assert "evsumo.travel.sumo" in graph["evsumo.travel.factory"]  # a lazy import
    assert "evsumo.engine.setup" in graph["evsumo.engine.run"]  # from package import module


def test_the_cycle_check_can_fail():
    assert import_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert import_cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle_between_evsumo_modules():
    assert import_cycles(import_graph()) == []


def test_the_engine_names_no_travel_model():
    graph = import_graph()
    for path in (PACKAGE / "engine").rglob("*.py"):
        deps = {d for d in graph[module_name(path)] if d.startswith("evsumo.travel.")}
        assert deps <= {"evsumo.travel.base", "evsumo.travel.factory"}, path.name
        named = [line.strip() for line in path.read_text().splitlines()
                 if re.search(r"\bsumo|teleport", line, re.IGNORECASE)]
        assert named == [], path.name


def private_reads(tree: ast.Module) -> list[str]:
    """``obj._name`` where ``obj`` is not ``self``/``cls`` (dunders and stdlib API excepted)."""
    found = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Attribute):
            continue
        attr = node.attr
        if not attr.startswith("_") or attr.startswith("__") or attr in PUBLIC_UNDERSCORE:
            continue
        if isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"):
            continue
        found.append(f"line {node.lineno}: {ast.unparse(node)}")
    return found


def test_no_module_reads_another_objects_private_attributes():
    reads = {name: hits for name, tree in sources().items() if (hits := private_reads(tree))}
    assert reads == {}


def test_the_private_check_can_fail():
    assert private_reads(ast.parse("travel._sumo.vehicle")) == ["line 1: travel._sumo"]
    assert private_reads(ast.parse("self._sumo; x.__class__; t._replace()")) == []
