"""No import circles inside the package, and imports point one way (down the floors of
docs/STYLE's house): every `import morphdistill...` in a module, top level or inside a function,
counts as an edge of the module graph."""

from __future__ import annotations

import ast
from pathlib import Path

import morphdistill

ROOT = Path(morphdistill.__file__).parent


def _graph() -> dict[str, set[str]]:
    mods = {}
    for p in ROOT.rglob("*.py"):
        parts = p.relative_to(ROOT.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        mods[name] = p

    def resolve(name: str) -> str:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name

    graph: dict[str, set[str]] = {m: set() for m in mods}
    for m, p in mods.items():
        for node in ast.walk(ast.parse(p.read_text())):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                targets = [f"{node.module}.{a.name}" for a in node.names]
            for t in targets:
                if t.startswith("morphdistill"):
                    r = resolve(t)
                    if r and r != m:
                        graph[m].add(r)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_circles_in_the_package():
    assert _cycles(_graph()) == []


# The floors, lowest first: a module may import its own floor and the ones below, never above.
# search, rl and distill share a floor (distill reads a map of search); serve and the CLI top it.
FLOORS = {
    "bodies": 0,
    "sim": 1,
    "controllers": 2,
    "evaluation": 3,
    "search": 4,
    "rl": 4,
    "distill": 4,
    "viz": 5,
    "experiments": 6,
    "report": 7,
    "serve": 8,
    "cli": 8,
    "__main__": 8,
}
# Used by every floor; they import only each other.
COMMON = {
    "errors",
    "names",
    "runs",
    "validation",
    "fileio",
    "stats",
    "progress",
    "configs",
    "options",
}


def _floor(module: str) -> int | None:
    """The floor of `module`: -1 for the common modules, None for the package itself."""
    parts = module.split(".")
    if len(parts) == 1:
        return None
    return -1 if parts[1] in COMMON else FLOORS[parts[1]]


def _upward(graph: dict[str, set[str]]) -> list[str]:
    out = []
    for m in sorted(graph):
        for r in sorted(graph[m]):
            fm, fr = _floor(m), _floor(r)
            if fm is None or fr is None:
                continue
            if (fm == -1 and fr != -1) or fr > fm:
                out.append(f"{m} -> {r}")
    return out


def test_the_direction_check_finds_an_upward_import():
    graph = {
        "morphdistill.sim.tasks": {"morphdistill.bodies.grid", "morphdistill.errors"},
        "morphdistill.distill.compare": {"morphdistill.experiments.unseen"},
        "morphdistill.validation": {"morphdistill.sim.tasks"},
    }
    assert _upward(graph) == [
        "morphdistill.distill.compare -> morphdistill.experiments.unseen",
        "morphdistill.validation -> morphdistill.sim.tasks",
    ]


def test_every_module_has_a_floor():
    assert all(_floor(m) is not None or m == "morphdistill" for m in _graph())


def test_imports_point_down_the_floors():
    assert _upward(_graph()) == []
