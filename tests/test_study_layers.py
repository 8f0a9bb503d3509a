"""The package layers (issue 20): no import cycle between the packages of sumo_grid, and
no library module imports a stage (the pipeline's command line excepted). Read from the
source with ``ast``, lazy imports inside functions included."""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

import sumo_grid

ROOT = Path(sumo_grid.__file__).parent
STAGE_IMPORTERS = {"run.py", "sweep.py"}
"""The command line that runs the pipeline may import the stages (that registers them)."""


def imports_of(path: Path) -> set[str]:
    """Every ``sumo_grid.*`` module a file imports, anywhere in it."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}
        elif isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
    return {m for m in out if m.startswith("sumo_grid.")}


def package_graph() -> dict[str, set[str]]:
    """Package -> the packages its modules import (packages: folders under sumo_grid)."""
    packages = {p.name for p in ROOT.iterdir() if (p / "__init__.py").is_file()}
    graph: dict[str, set[str]] = defaultdict(set)
    for path in ROOT.rglob("*.py"):
        rel = path.relative_to(ROOT).parts
        if len(rel) < 2 or rel[0] not in packages:
            continue
        for mod in imports_of(path):
            target = mod.split(".")[1]
            if target in packages and target != rel[0]:
                graph[rel[0]].add(target)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every elementary cycle's first appearance found by depth-first search."""
    found, seen = [], set()

    def visit(node: str, path: list[str]) -> None:
        for nxt in sorted(graph.get(node, ())):
            if nxt in path:
                cycle = path[path.index(nxt):]
                key = frozenset(cycle)
                if key not in seen:
                    seen.add(key)
                    found.append([*cycle, nxt])
            elif len(path) < 12:
                visit(nxt, [*path, nxt])

    for start in sorted(graph):
        visit(start, [start])
    return found


def test_the_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == [["a", "b", "c", "a"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle_between_packages():
    graph = package_graph()
    assert "rollout" in graph and "rl" in graph  # the graph is read, not empty
    assert cycles(graph) == []


def test_no_library_module_imports_a_stage():
    offenders = []
    for path in ROOT.rglob("*.py"):
        rel = path.relative_to(ROOT)
        if rel.parts[0] == "stages" or rel.as_posix() in STAGE_IMPORTERS:
            continue
        if any(m == "sumo_grid.stages" or m.startswith("sumo_grid.stages.")
               for m in imports_of(path)):
            offenders.append(rel.as_posix())
    assert offenders == []
