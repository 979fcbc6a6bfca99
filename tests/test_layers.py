"""Layers point down only: scenario, then runner (trials, batching, reports), then
backends, then core (docs/backends.md, "Layers").

Every module of the package is parsed with `ast` (no import is executed) and every
import statement is collected, including those inside functions; imports under
`if TYPE_CHECKING:` are skipped (they never run). From these the intra-package import
graph is built, and the tests fail on any import cycle, naming it, and on any module
of kickbench.backends or kickbench.core importing something above its layer:
backends may import backends and core, core only core.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "kickbench"
# package -> source folder (pyproject.toml's [tool.setuptools.package-dir])
SOURCES = {"kickbench": ROOT / "kickbench", "kickbench.core": ROOT / "core",
           "kickbench.backends": ROOT / "backends", "kickbench.scenarios": ROOT / "scenarios"}
# layer -> the packages its modules may import from
ALLOWED = {"kickbench.core": ("kickbench.core",),
           "kickbench.backends": ("kickbench.backends", "kickbench.core")}


# --- the graph ------------------------------------------------------------------
def package_sources(sources: dict[str, Path] = SOURCES) -> dict[str, str]:
    """Module name -> source text of every module of the package (packages as
    their __init__)."""
    out = {}
    for pkg, folder in sources.items():
        for f in sorted(folder.glob("*.py")):
            name = pkg if f.stem == "__init__" else f"{pkg}.{f.stem}"
            out[name] = f.read_text()
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or \
        (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imports(tree: ast.AST):
    """Every Import / ImportFrom node, at any depth, outside `if TYPE_CHECKING:`."""
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            stack.extend(node.orelse)
            continue
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        stack.extend(ast.iter_child_nodes(node))


def _package_of(module: str, modules: dict[str, str], sources: dict[str, Path]) -> str:
    """The package a module's relative imports resolve against."""
    return module if module in sources else module.rpartition(".")[0]


def import_graph(modules: dict[str, str], package: str = PACKAGE,
                 sources: dict[str, Path] | None = None) -> dict[str, dict[str, int]]:
    """module -> {imported package module: line of the first such import}.

    `modules` maps module names to source text; names that are packages are those in
    `sources` (default: every name that is a prefix of another). Only imports of
    modules in `modules` are kept: `from .x import y` is an edge to `x.y` when that
    is a module, else to `x`; `import a.b` an edge to `a.b`. The parent packages an
    import runs implicitly (their __init__, empty here) are not edges, nor is a
    module importing itself."""
    if sources is None:
        sources = {m: Path() for m in modules if any(o.startswith(m + ".") for o in modules)}
    graph: dict[str, dict[str, int]] = {}
    for mod, text in modules.items():
        edges: dict[str, int] = {}
        pkg = _package_of(mod, modules, sources)
        for node in _imports(ast.parse(text, filename=mod)):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                if node.level:
                    base = pkg.split(".")
                    base = base[:len(base) - (node.level - 1)]
                    base = ".".join(base + ([node.module] if node.module else []))
                else:
                    base = node.module or ""
                for a in node.names:
                    sub = f"{base}.{a.name}"
                    targets.append(sub if sub in modules else base)
            for t in targets:
                # `import a.b.c` runs a, a.b and a.b.c; only edges to modules of the package count
                while t and t not in modules:
                    t = t.rpartition(".")[0]
                if t and t != mod and (t == package or t.startswith(package + ".")):
                    edges.setdefault(t, node.lineno)
        graph[mod] = edges
    return graph


def find_cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """Every strongly connected component of more than one module, each as one
    shortest cycle through its first module (by name): [a, b, ..., a]."""
    index, low, on, stack, comps = {}, {}, set(), [], []
    counter = [0]

    def strong(v):  # Tarjan
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, {}):
            if w not in graph:
                continue
            if w not in index:
                strong(w)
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
                comps.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            strong(v)
    cycles = []
    for comp in comps:  # a shortest path back to the start, inside the component
        start, members = comp[0], set(comp)
        prev, frontier, found = {start: None}, [start], None
        while frontier and found is None:
            nxt = []
            for v in frontier:
                for w in sorted(graph[v]):
                    if w == start:
                        found = v
                        break
                    if w in members and w not in prev:
                        prev[w] = v
                        nxt.append(w)
                if found is not None:
                    break
            frontier = nxt
        path, v = [start], found
        while v is not None and v != start:
            path.insert(1, v)
            v = prev[v]
        cycles.append(path + [start])
    return cycles


def layer_violations(graph: dict[str, dict[str, int]], allowed=ALLOWED) -> list[str]:
    """'module:line imports target' for every import that points up a layer."""
    out = []
    for mod, edges in sorted(graph.items()):
        layer = next((p for p in allowed if mod == p or mod.startswith(p + ".")), None)
        if layer is None:
            continue
        for target, line in sorted(edges.items()):
            if not any(target == p or target.startswith(p + ".") for p in allowed[layer]):
                out.append(f"{mod}:{line} imports {target} (a {layer} module may import only "
                           f"{' and '.join(allowed[layer])})")
    return out


def _describe(graph, cycle):
    return " -> ".join(f"{a} (line {graph[a][b]})" for a, b in zip(cycle, cycle[1:])) + f" -> {cycle[-1]}"


# --- the package ----------------------------------------------------------------
@pytest.fixture(scope="module")
def graph():
    return import_graph(package_sources(), sources=SOURCES)


def test_the_graph_sees_the_package(graph):
    """A sanity check of the parser on known edges (top-level, relative, in functions)."""
    assert len(graph) >= 40
    assert "kickbench.core.gait" in graph["kickbench.core.controller"]
    assert "kickbench.core.kicks" in graph["kickbench.core.controller"]  # from . import kicks
    assert "kickbench.backends.base" in graph["kickbench.backends.mujoco_backend"]
    assert "kickbench.runner" in graph["kickbench.cli"]  # imported inside functions
    assert "kickbench.core.kick_metrics" in graph["kickbench.kick_trial"]  # from .core import kick_metrics


def test_no_import_cycles(graph):
    cycles = find_cycles(graph)
    assert not cycles, "import cycles:\n" + "\n".join(_describe(graph, c) for c in cycles)


def test_backends_and_core_import_only_downwards(graph):
    bad = layer_violations(graph)
    assert not bad, "imports that point up a layer:\n" + "\n".join(bad)


# --- the checks can fail --------------------------------------------------------
FAKE = {
    "kickbench": "",
    "kickbench.core": "",
    "kickbench.backends": "",
    "kickbench.scenario": "from .kick_scenario import Kick\n",
    "kickbench.kick_scenario": "def parse():\n    from .scenario import _Table\n",
    "kickbench.runner": "from . import batch\nfrom .seeds import seed\n",
    "kickbench.batch": "import kickbench.runner\n",
    "kickbench.seeds": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .runner import Cell\n",
    "kickbench.core.a": "from . import b\nimport numpy\n",
    "kickbench.core.b": "def f():\n    from .. import scenario\n",
    "kickbench.kick_metrics": "import numpy as np\n",
    "kickbench.backends.x": "from ..core import a\nfrom .. import kick_metrics\n"
                            "def run():\n    from ..runner import run\n",
}


def test_cycles_and_upward_imports_are_found_in_a_synthetic_package():
    g = import_graph(FAKE)
    assert g["kickbench.core.a"] == {"kickbench.core.b": 1}  # numpy is outside the package
    assert "kickbench.runner" not in g["kickbench.seeds"]  # TYPE_CHECKING only
    assert g["kickbench.backends.x"] == {"kickbench.core.a": 1, "kickbench.kick_metrics": 2, "kickbench.runner": 4}
    cycles = find_cycles(g)
    assert ["kickbench.kick_scenario", "kickbench.scenario", "kickbench.kick_scenario"] in cycles
    assert ["kickbench.batch", "kickbench.runner", "kickbench.batch"] in cycles
    assert len(cycles) == 2
    assert "kickbench.kick_scenario (line 2) -> kickbench.scenario (line 1) -> kickbench.kick_scenario" in \
        [_describe(g, c) for c in cycles]
    bad = layer_violations(g)
    assert [b.split(" (")[0] for b in bad] == ["kickbench.backends.x:2 imports kickbench.kick_metrics",
                                               "kickbench.backends.x:4 imports kickbench.runner",
                                               "kickbench.core.b:2 imports kickbench.scenario"]
    # a longer cycle (a -> b -> c -> a, with a shortcut d -> a off it), found as its shortest path
    g = import_graph({"kickbench": "", "kickbench.a": "from . import b\n", "kickbench.b": "from .c import f\n",
                      "kickbench.c": "def f():\n    import kickbench.a.x\n", "kickbench.d": "from . import a\n"})
    assert find_cycles(g) == [["kickbench.a", "kickbench.b", "kickbench.c", "kickbench.a"]]
    assert not find_cycles(import_graph({"kickbench": "", "kickbench.a": "from . import a\nimport os\n"}))
