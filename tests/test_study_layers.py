"""The layers (issues 20 and 30), read from the source with ``ast``, every import
included (lazy ones inside functions and ``TYPE_CHECKING`` ones too):

- the layer table of ``docs/architecture.md`` is the order: a module imports only modules
  of its own layer or of the layers above it in the table (the lower layers);
- no two modules import each other, directly or round a cycle;
- no library module imports a stage (the pipeline's command line excepted);
- every module of the package is in exactly one layer of the table, so the page cannot
  leave a module out."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import sumo_grid

ROOT = Path(sumo_grid.__file__).parent
PAGE = ROOT.parent / "docs" / "architecture.md"
STAGE_IMPORTERS = {"sumo_grid.run", "sumo_grid.launch", "sumo_grid.sweep"}
"""The command line that runs the pipeline may import the stages (that registers them)."""


def modules() -> dict[str, Path]:
    """Every module of the package by dotted name (a package by its ``__init__``)."""
    out = {}
    for path in ROOT.rglob("*.py"):
        parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def imports_of(path: Path, known: dict[str, Path]) -> set[str]:
    """The package's modules a file imports, anywhere in it (``from a import b`` counts
    as ``a.b`` where that is a module, else as ``a``)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in known
                     else node.module for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        for name in names:
            while name and name not in known:
                name = name.rpartition(".")[0]
            if name.startswith("sumo_grid"):
                out.add(name)
    return out


def graph() -> dict[str, set[str]]:
    """Module -> the package's modules it imports (itself left out)."""
    known = modules()
    return {m: imports_of(p, known) - {m} for m, p in known.items()}


def layer_table(text: str) -> list[tuple[str, list[str]]]:
    """The page's layer table: (layer, its members) from its first row to its last; a
    member is a package folder (``envs/``) or a module (``pipeline.py``,
    ``study/methods.py``, ``__init__.py`` for the package itself)."""
    rows = []
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("| ") and len(cells) >= 3 and cells[0] not in ("layer", "---"):
            rows.append((cells[0], re.findall(r"`([^`]+)`", cells[1])))
    return rows


def layer_of(table: list[tuple[str, list[str]]]) -> dict[str, int]:
    """Every module's layer index, the most specific member naming it deciding."""
    known, out = modules(), {}
    for module, path in known.items():
        rel = path.relative_to(ROOT).as_posix()
        best = None
        for i, (_, members) in enumerate(table):
            for member in members:
                hit = rel == member or (member.endswith("/") and rel.startswith(member))
                if hit and (best is None or len(member) > best[1]):
                    best = (i, len(member))
        if best is not None:
            out[module] = best[0]
    return out


def cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(g.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(g):
        if v not in index:
            visit(v)
    return found


def test_the_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_the_layer_rule_finds_an_upward_import():
    table = [("low", ["atomic.py"]), ("high", ["envs/"])]
    layers = layer_of(table)
    assert layers["sumo_grid.atomic"] == 0 and layers["sumo_grid.envs.base"] == 1
    assert "sumo_grid.envs.base" in graph()["sumo_grid.envs.sumo"]  # the graph is read


def test_no_import_cycle_between_modules():
    g = graph()
    assert sum(map(len, g.values())) > 200  # the graph is read, not empty
    assert cycles(g) == []


def test_every_module_is_in_one_layer_of_the_page():
    table = layer_table(PAGE.read_text())
    assert len(table) >= 8, table
    layers = layer_of(table)
    assert sorted(set(modules()) - set(layers)) == []


def test_each_module_imports_only_its_layer_and_those_below():
    table = layer_table(PAGE.read_text())
    layers = layer_of(table)
    upward = [f"{m} ({table[layers[m]][0]}) imports {t} ({table[layers[t]][0]})"
              for m, targets in graph().items() for t in sorted(targets)
              if layers[t] > layers[m]]
    assert upward == []


def test_no_library_module_imports_a_stage():
    offenders = [m for m, targets in graph().items()
                 if not m.startswith("sumo_grid.stages") and m not in STAGE_IMPORTERS
                 and any(t.startswith("sumo_grid.stages") for t in targets)]
    assert offenders == []
