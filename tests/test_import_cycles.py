"""No module of ``torchrl_r2`` imports a module that imports it back: at run time, under TYPE_CHECKING, or in a function.

The graph is read from the source with ``ast``: an edge for every ``import`` and ``from ... import``
of a ``torchrl_r2`` module, wherever the statement sits. Importing ``a.b.c`` from outside the
package ``a.b`` also runs ``a/b/__init__.py``, so it adds an edge to ``a.b`` too (not to the root
package, which every import runs first). Any strongly connected set of two or more modules is a cycle.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "torchrl_r2"
PACKAGE = ROOT.name

#: No cycle remains, and no import inside a function hides one (``train_or_resume`` moved to the recipe,
#: the run config imports at the top). Add nothing here: break the cycle instead.
KNOWN_CYCLES: list[set[str]] = []
KNOWN_FUNCTION_IMPORTS: set[str] = set()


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
    """Every torchrl_r2 module a file imports, and whether the statement sits in a function."""

    def __init__(self, module: str):
        self.module, self.depth, self.found = module, 0, []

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


def import_graph(*, skip_function_imports_of: set[str] = frozenset()) -> dict[str, set[str]]:
    """``module -> the torchrl_r2 modules it imports`` (with the packages their import runs)."""
    graph: dict[str, set[str]] = {}
    for module, path in MODULES.items():
        visitor = _Imports(module)
        visitor.visit(ast.parse(path.read_text(), filename=str(path)))
        edges = graph.setdefault(module, set())
        for target, in_function in visitor.found:
            if in_function and module in skip_function_imports_of:
                continue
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
    graph = import_graph()
    assert "torchrl_r2.methods.registry" in graph["torchrl_r2.config"]  # a top-level import
    assert "torchrl_r2.config" in graph["torchrl_r2.modules.world_model"]  # under TYPE_CHECKING
    assert "torchrl_r2.analysis.runs" in graph["torchrl_r2.analysis.policy_file"]  # inside a function
    assert "torchrl_r2.objectives" in graph["torchrl_r2.methods.r2dreamer"]  # the package its import runs


def test_no_module_imports_one_that_imports_it_back():
    found = cycles(import_graph(skip_function_imports_of=KNOWN_FUNCTION_IMPORTS))
    assert [c for c in found if c not in KNOWN_CYCLES] == []


def test_the_config_imports_no_loss():
    graph, seen, todo = import_graph(), set(), ["torchrl_r2.config"]
    while todo:
        module = todo.pop()
        if module not in seen:
            seen.add(module)
            todo.extend(graph[module])
    assert not {m for m in seen if m.startswith(("torchrl_r2.objectives", "torchrl_r2.modules"))}, sorted(seen)


def test_no_cycle_at_all():
    assert cycles(import_graph()) == []


#: The layers of docs/extending.md ("The package's layers"), bottom first: a module imports its own
#: layer and those below it only.
LAYERS = [
    {"validation", "_torchrl_compat", "cells", "loss_settings", "precision", "profiling", "cpu_memory", "optim"},
    {"envs", "transforms"},
    {"modules", "objectives", "methods", "config"},
    {"agent", "stepper", "compile_cells", "sample", "registry", "__init__"},
    {"training"},
    {"analysis"},
]


def _layer(module: str) -> int:
    name = module.split(".")[1] if "." in module else "__init__"
    return next(level for level, names in enumerate(LAYERS) if name in names)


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
