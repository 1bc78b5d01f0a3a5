"""The package's layers, as ``docs/extending.md`` draws them: no import upward, no cycle, no hidden import.

The graph is read from the source with ``ast``: an edge for every ``import`` and ``from ... import``
of a ``torchrl_r2`` module, wherever the statement sits (at the top, under ``TYPE_CHECKING``, in a
function). Importing ``a.b.c`` from outside the package ``a.b`` also runs ``a/b/__init__.py``, so it
adds an edge to ``a.b`` too (not to the root package, which every import runs first). Any strongly
connected set of two or more modules is a cycle, and any edge from a layer to one above it is refused.
An ``importlib`` (or ``__import__``) call that names a module of the package is refused as well: it
would be an edge the graph cannot see.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "torchrl_r2"
PACKAGE = ROOT.name


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(path): path for path in ROOT.rglob("*.py")}
PACKAGES = {name for name, path in MODULES.items() if path.name == "__init__.py"}


def _resolve(name: str) -> str | None:
    """The module ``name`` names, or the package it is an attribute of; ``None`` outside torchrl_r2."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


class _Imports(ast.NodeVisitor):
    """Every torchrl_r2 module a file imports, whether the statement sits in a function, and dynamic imports."""

    def __init__(self, module: str):
        self.module, self.depth, self.found, self.dynamic = module, 0, [], []

    def visit_FunctionDef(self, node):
        self.depth += 1
        self.generic_visit(node)
        self.depth -= 1

    visit_AsyncFunctionDef = visit_FunctionDef

    def _add(self, name: str) -> None:
        target = _resolve(name) if name.split(".")[0] == PACKAGE else None
        if target is not None and target != self.module:
            self.found.append((target, self.depth > 0))

    def visit_Import(self, node):
        for alias in node.names:
            self._add(alias.name)

    def visit_ImportFrom(self, node):
        base = node.module or ""
        if node.level:  # relative: from the importing module's package
            package = self.module if self.module in PACKAGES else self.module.rpartition(".")[0]
            for _ in range(node.level - 1):
                package = package.rpartition(".")[0]
            base = f"{package}.{base}" if base else package
        for alias in node.names:
            full = f"{base}.{alias.name}"
            self._add(full if full in MODULES else base)

    def visit_Call(self, node):
        function = node.func
        name = function.attr if isinstance(function, ast.Attribute) else getattr(function, "id", "")
        if name in ("import_module", "__import__") and node.args:
            text = ast.unparse(node.args[0])
            if PACKAGE in text or (isinstance(node.args[0], ast.Constant) and str(node.args[0].value).startswith(".")):
                self.dynamic.append(f"line {node.lineno}: {ast.unparse(node)}")
        self.generic_visit(node)


def visit_source(module: str, source: str) -> _Imports:
    visitor = _Imports(module)
    visitor.visit(ast.parse(source))
    return visitor


def import_graph() -> dict[str, set[str]]:
    """``module -> the torchrl_r2 modules it imports`` (with the packages their import runs)."""
    graph: dict[str, set[str]] = {}
    for module, path in MODULES.items():
        visitor = visit_source(module, path.read_text())
        edges = graph.setdefault(module, set())
        for target, _ in visitor.found:
            edges.add(target)
            parent = target.rpartition(".")[0]
            while parent and parent != PACKAGE:  # a.b.c runs a/b/__init__.py, unless we are inside a.b
                if not module.startswith(f"{parent}.") and parent != module:
                    edges.add(parent)
                parent = parent.rpartition(".")[0]
    return graph


def cycles(graph: dict[str, set[str]]) -> list[set[str]]:
    """The strongly connected sets of two or more modules (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[set[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for target in sorted(graph.get(node, ())):
            if target not in index:
                visit(target)
                low[node] = min(low[node], low[target])
            elif target in on_stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component = set()
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.add(member)
                if member == node:
                    break
            if len(component) > 1:
                found.append(component)

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return found


def test_the_graph_sees_every_kind_of_import():
    source = """
from typing import TYPE_CHECKING
from torchrl_r2.validation import check_number
if TYPE_CHECKING:
    from torchrl_r2.config import R2DreamerConfig
def build():
    from torchrl_r2.agent import make_agent
    import importlib
    return importlib.import_module("torchrl_r2.training.trainer")
"""
    visitor = visit_source("torchrl_r2.modules.projector", source)
    found = dict(visitor.found)
    assert found == {"torchrl_r2.validation": False, "torchrl_r2.config": False, "torchrl_r2.agent": True}
    assert visitor.dynamic == ["line 9: importlib.import_module('torchrl_r2.training.trainer')"]
    graph = import_graph()
    assert "torchrl_r2.methods" in graph["torchrl_r2.config"]  # a top-level import
    assert "torchrl_r2.training.trainer" in graph["torchrl_r2.training"]  # inside a function (the lazy names)
    assert "torchrl_r2.objectives" in graph["torchrl_r2.methods.r2dreamer"]  # the package its import runs


def test_no_module_imports_one_that_imports_it_back():
    assert cycles(import_graph()) == []


def test_no_module_imports_the_package_by_name():
    found = {module: visit_source(module, path.read_text()).dynamic for module, path in MODULES.items()}
    assert {module: calls for module, calls in found.items() if calls} == {}


#: The layers of docs/extending.md ("The package's layers"), bottom first: a module imports its own
#: layer and those below it only.
LAYERS = [
    {"validation", "registry", "_torchrl_compat", "cells", "settings", "precision", "profiling", "cpu_memory", "optim"},
    {"envs", "transforms"},
    {"modules"},
    {"objectives"},
    {"methods"},
    {"config"},
    {"nets", "learner_loss", "agent", "stepper", "regional_compile", "sample", "__init__"},
    {"training"},
    {"analysis"},
]


def _layer(module: str) -> int:
    name = module.split(".")[1] if "." in module else "__init__"
    return next(level for level, names in enumerate(LAYERS) if name in names)


def test_every_module_has_a_layer():
    assert {_layer(module) for module in MODULES} <= set(range(len(LAYERS)))


def test_each_layer_imports_only_the_layers_below():
    upward = sorted(
        (module, target)
        for module, targets in import_graph().items()
        for target in targets
        if _layer(target) > _layer(module)
    )
    assert upward == []


def test_the_envs_and_transforms_import_the_helpers_only():
    for module, targets in import_graph().items():
        if _layer(module) == 1:
            package = ".".join(module.split(".")[:2])
            others = {t for t in targets if _layer(t) != 0 and not (t == package or t.startswith(f"{package}."))}
            assert others == set(), module
