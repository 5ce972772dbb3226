"""The benchmark scripts import names the package still has.

The benchmarks are run by hand (``make bench``, ``python bench/bench_*.py``), not in the test suite;
their imports of flatrack's own names sit inside functions, so a renamed function would only show when
someone runs them. Every ``from flatrack... import name`` in ``bench/*.py`` must resolve.
"""

import ast
import importlib
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "bench"


def _flatrack_imports():
    for path in sorted(BENCH.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "flatrack":
                for alias in node.names:
                    yield pytest.param(node.module, alias.name, id=f"{path.name}:{node.lineno}:{alias.name}")


IMPORTS = list(_flatrack_imports())


def test_the_benchmarks_import_something_of_flatrack():
    assert len(IMPORTS) >= 10


@pytest.mark.parametrize(("module", "name"), IMPORTS)
def test_bench_import_resolves(module, name):
    mod = importlib.import_module(module)
    if not hasattr(mod, name):
        # ``from package import submodule``
        importlib.import_module(f"{module}.{name}")
