"""The import graph of src/flatrack, drawn from the source: no import circle, and every layer imports
only the layers before it.

Edges are every ``import`` and ``from ... import`` naming a flatrack module, at module level and inside
functions alike (a deferred import still makes a circle: it only moves where it bites). Imports made
with ``importlib.import_module`` (the lazy exports of ``flatrack`` and ``flatrack.apps.sweep``) are
not drawn; they name modules of a later layer on purpose and run on first use only.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"

#: The layers in order: a module may import its own layer and those before it. The first holds the
#: package itself (``flatrack.__version__``) and the modules every layer uses.
LAYERS = (
    ("flatrack", "flatrack.errors", "flatrack.extras", "flatrack._lazy", "flatrack.cpus",
     "flatrack.strict_json", "flatrack._cffi_build", "flatrack.safe_files"),
    ("flatrack.core",),
    ("flatrack.control",),
    ("flatrack.simulation",),
    ("flatrack.io",),
    ("flatrack.synthesis",),
    ("flatrack.api",),
    ("flatrack.ros2",),
    ("flatrack.apps",),
)


def module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph(src: Path = SRC) -> dict[str, set[str]]:
    """Module -> the flatrack modules it imports (source modules only: not the compiled ``_ftk``)."""
    files = {module_name(p): p for p in (src / "flatrack").rglob("*.py")}
    graph = {}
    for name, path in files.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        targets = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets |= {alias.name for alias in node.names}
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[:len(package.split(".")) - (node.level - 1)]
                    module = ".".join(base + ([node.module] if node.module else []))
                else:
                    module = node.module or ""
                # `from pkg import sub` imports the module pkg.sub when there is one, else a name of pkg.
                targets |= {f"{module}.{a.name}" if f"{module}.{a.name}" in files else module for a in node.names}
        graph[name] = {t for t in targets if t in files and t != name}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative), sorted."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return sorted(found)


def layer(module: str) -> int:
    for rank, prefixes in enumerate(LAYERS):
        if any(module == p or (rank and module.startswith(p + ".")) for p in prefixes):
            return rank
    raise AssertionError(f"{module}: in no layer of tests/test_import_graph.py:LAYERS (add it to one)")


GRAPH = import_graph()


def test_the_graph_is_drawn_from_module_and_function_level_imports():
    # A graph that missed imports would pass every check below: these edges are known to exist.
    assert "flatrack.apps.cli_common" in GRAPH["flatrack.apps.cli"]             # module level
    assert "flatrack.apps.cli_common" in GRAPH["flatrack.apps.sweep.cli"]       # inside the handler
    assert "flatrack.simulation.scenario" in GRAPH["flatrack.io.scenario"]      # from-import of names
    assert {"flatrack.apps.analyze", "flatrack.apps.synth_cli"} <= GRAPH["flatrack.apps.cli"]  # from pkg import mod
    assert len(GRAPH) > 80


def test_cycle_finder_finds_a_circle_through_a_deferred_import():
    # The circle this package had: the subcommands imported their shared helpers back from the CLI.
    graph = {name: set(targets) for name, targets in GRAPH.items()}
    graph["flatrack.apps.cli_common"].add("flatrack.apps.cli")
    assert ["flatrack.apps.cli", "flatrack.apps.cli_common"] in [
        [m for m in c if m in ("flatrack.apps.cli", "flatrack.apps.cli_common")] for c in cycles(graph)]
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_circle_anywhere_in_the_package():
    assert cycles(GRAPH) == []


def test_the_shared_cli_helpers_import_no_subcommand_and_nothing_imports_the_cli():
    assert {t for t in GRAPH["flatrack.apps.cli_common"] if t.startswith("flatrack.apps")} == set()
    assert [m for m, targets in GRAPH.items() if "flatrack.apps.cli" in targets] == []


@pytest.mark.parametrize("module", sorted(GRAPH))
def test_each_module_imports_only_its_own_and_earlier_layers(module):
    later = sorted(t for t in GRAPH[module] if layer(t) > layer(module))
    assert later == [], f"{module} (layer {layer(module)}) imports a later layer: {later}"
