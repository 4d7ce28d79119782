"""The subpackages of `assistant/` form layers: no import cycle between them.

The graph has one node per subpackage (`scene`, `perception`, ..., `cli`) and an edge A -> B when
any module of A imports from B, at module level or inside a function (a deferred import is still
a dependency; it only hides the cycle from Python). Top-level modules (`assistant/relation.py`,
`errors.py`, ...) sit below every package and are not nodes. A cycle means two packages cannot be
understood, tested or moved one without the other; the lower one must not know the higher one.

Cycles that need a redesign rather than a move are listed in `KNOWN_CYCLES`, each with what
closes it. The list may only shrink: a new cycle fails, and so does a listed one that is gone (so
that it is struck off).
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

import assistant

ROOT = Path(assistant.__file__).parent
PACKAGES = sorted(p.name for p in ROOT.iterdir() if p.is_dir() and (p / "__init__.py").exists())

KNOWN_CYCLES: dict[frozenset[str], str] = {}
"""Strongly connected groups of packages that are still cyclic, and what closes each (empty: the layers hold)."""


def imported_modules(source: str, package: str) -> set[str]:
    """Every `assistant...` module a source imports, at any depth (functions included); `package` (e.g.
    "assistant.scene") resolves relative imports. `from X import name` also yields X.name (it may be a module)."""
    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against this file's package
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            found.add(module)
            found.update(f"{module}.{alias.name}" for alias in node.names)
    return {m for m in found if m == "assistant" or m.startswith("assistant.")}


def package_of(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in PACKAGES else None


def import_graph() -> dict[str, dict[str, list[str]]]:
    """graph[A][B]: the modules of A that import from B (A != B)."""
    graph: dict[str, dict[str, list[str]]] = {p: defaultdict(list) for p in PACKAGES}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            source_package = ".".join(path.relative_to(ROOT.parent).parts[:-1])
            for module in imported_modules(path.read_text(), source_package):
                target = package_of(module)
                if target and target != package:
                    where = str(path.relative_to(ROOT))
                    if where not in graph[package][target]:
                        graph[package][target].append(where)
    return graph


def strongly_connected(graph: dict[str, dict[str, list[str]]]) -> list[frozenset[str]]:
    """Tarjan's algorithm: the groups of packages that reach each other (size > 1 only)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    groups: list[frozenset[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for successor in sorted(graph[node]):
            if successor not in index:
                visit(successor)
                low[node] = min(low[node], low[successor])
            elif successor in on_stack:
                low[node] = min(low[node], index[successor])
        if low[node] == index[node]:
            group = set()
            while True:
                member = stack.pop()
                on_stack.discard(member)
                group.add(member)
                if member == node:
                    break
            if len(group) > 1:
                groups.append(frozenset(group))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return groups


def cycles(graph: dict[str, dict[str, list[str]]], limit: int = 50) -> list[list[str]]:
    """Elementary cycles (each once, from its smallest package), for the message."""
    found: list[list[str]] = []

    def walk(start: str, node: str, path: list[str]) -> None:
        for successor in sorted(graph[node]):
            if len(found) >= limit:
                return
            if successor == start:
                found.append(path + [start])
            elif successor > start and successor not in path:
                walk(start, successor, path + [successor])

    for start in sorted(graph):
        walk(start, start, [start])
    return found


def describe(graph: dict[str, dict[str, list[str]]], cycle: list[str]) -> str:
    steps = []
    for a, b in zip(cycle, cycle[1:]):
        steps.append(f"  {a} -> {b}: {', '.join(graph[a][b])}")
    return " -> ".join(cycle) + "\n" + "\n".join(steps)


def test_imports_at_module_and_function_level_both_count():
    """A deferred import inside a function is a dependency too, and relative imports are resolved."""
    source = ("import assistant.scene.world\n"
              "def f():\n"
              "    from assistant.motion import place\n"
              "    from ..study.records import TrialRecord\n")
    modules = imported_modules(source, "assistant.pipeline")
    assert {"assistant.scene.world", "assistant.motion", "assistant.study.records"} <= modules
    assert {package_of(m) for m in modules} == {"scene", "motion", "study"}


def test_a_cycle_is_found_and_named():
    """Two packages that import each other form one group; a package that is only imported does not."""
    graph = {"a": {"b": ["a/x.py"]}, "b": {"a": ["b/y.py"]}, "c": {"a": ["c/z.py"]}}
    assert strongly_connected(graph) == [frozenset({"a", "b"})]
    assert cycles(graph) == [["a", "b", "a"]]
    assert describe(graph, ["a", "b", "a"]) == "a -> b -> a\n  a -> b: a/x.py\n  b -> a: b/y.py"


def test_the_graph_covers_every_subpackage():
    """Every subpackage of assistant/ is a node, and the command line sits above the pipeline."""
    graph = import_graph()
    assert {"scene", "perception", "pipeline", "study", "cli"} <= set(graph)
    assert "pipeline" in graph["cli"] and "cli" not in graph["pipeline"]


def test_no_import_cycle_between_subpackages():
    """No new cycle between subpackages; the known ones (listed with their reason) may only go away."""
    graph = import_graph()
    found = strongly_connected(graph)
    every_cycle = cycles(graph)
    if every_cycle:
        print(f"\n{len(found)} cyclic group(s): {[sorted(g) for g in found]}")
        for cycle in every_cycle:
            print(describe(graph, cycle))
    new = [g for g in found if g not in KNOWN_CYCLES]
    gone = [g for g in KNOWN_CYCLES if g not in found]
    assert not new, "new import cycle(s) between subpackages:\n" + "\n".join(
        describe(graph, c) for c in every_cycle if any(set(c) <= g for g in new))
    assert not gone, f"listed cycles that no longer exist, strike them off KNOWN_CYCLES: {[sorted(g) for g in gone]}"
