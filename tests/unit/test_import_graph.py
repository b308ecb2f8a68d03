"""The import graph of offboard/ and mock_autopilot/: no cycles, and the mock's parts do not reach into its server.

Static: every `import` / `from ... import` in each module's source (module level, inside functions and under
`if TYPE_CHECKING:` alike, since a cycle papered over by a late or type-only import is still a cycle of
dependencies), resolved to the project's own modules, read with `ast` (nothing is imported). `from pkg import name`
is an edge to pkg.name when that is a module, else to pkg. Edges to a parent package's `__init__` that Python adds
implicitly are not counted (a package's `__init__` here imports nothing of its own).
"""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("offboard", "mock_autopilot")
SERVER_IMPORTERS_ALLOWED = {"mock_autopilot.cli", "mock_autopilot.__main__"}     # the entry points


def modules(root: Path, packages=PACKAGES) -> dict[str, Path]:
    """Dotted module name -> source file, for every .py below the packages."""
    out = {}
    for pkg in packages:
        for f in sorted((root / pkg).rglob("*.py")):
            parts = list(f.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = f
    return out


def _targets(name: str, path: Path, node: ast.AST, known: dict[str, Path]) -> set[str]:
    if isinstance(node, ast.Import):
        return {a.name for a in node.names if a.name in known}
    assert isinstance(node, ast.ImportFrom)
    if node.level:
        base = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
        base = base[:len(base) - node.level + 1]
        mod = ".".join(base + ([node.module] if node.module else []))
    else:
        mod = node.module or ""
    out = set()
    for a in node.names:
        sub = f"{mod}.{a.name}"
        if sub in known:
            out.add(sub)
        elif mod in known:
            out.add(mod)
    return out


def import_graph(root: Path = ROOT, packages=PACKAGES) -> dict[str, set[str]]:
    """module -> the project modules it imports anywhere in its source."""
    known = modules(root, packages)
    graph = {}
    for name, path in known.items():
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                deps |= _targets(name, path, node, known)
        deps.discard(name)
        graph[name] = deps
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_no_import_cycle_in_offboard_and_mock_autopilot():
    graph = import_graph()
    assert len(graph) > 50 and "mock_autopilot.server" in graph and "offboard.flight" in graph
    assert cycles(graph) == []


def test_only_the_entry_points_import_the_mock_server():
    graph = import_graph()
    importers = {m for m, deps in graph.items() if "mock_autopilot.server" in deps and m.startswith("mock_autopilot")}
    assert importers <= SERVER_IMPORTERS_ALLOWED, sorted(importers - SERVER_IMPORTERS_ALLOWED)


def test_the_checker_finds_a_cycle_hidden_behind_type_checking(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from .b import B\n")
    (pkg / "b.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .c import C\n")
    (pkg / "c.py").write_text("def f():\n    import pkg.a\n")
    (pkg / "d.py").write_text("from pkg import a, c\n")
    graph = import_graph(tmp_path, ("pkg",))
    assert graph["pkg.d"] == {"pkg.a", "pkg.c"}
    assert cycles(graph) == [["pkg.a", "pkg.b", "pkg.c"]]
    (pkg / "c.py").write_text("def f():\n    import json\n")
    assert cycles(import_graph(tmp_path, ("pkg",))) == []


def test_offboards_schemas_do_not_import_the_mock():
    """The flight program loads its settings without the simulator; the mock's schemas extend offboard's."""
    graph = import_graph()
    for name in ("offboard.settings", "offboard.config", "offboard.build"):
        assert not [d for d in graph[name] if d.startswith("mock_autopilot")], name
    assert "offboard.settings" in graph["mock_autopilot.settings"]
