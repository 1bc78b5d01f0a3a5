"""No function of the package is longer than :data:`MOST_LINES` lines of code.

A line of code is a line of the function (its decorators included) that is not blank, not only a
comment and not part of its docstring; a nested function's lines count in the function around it
too. A function that grows past the limit is split into named steps, as ``Trainer.__init__`` and
``make_agent`` were.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "torchrl_r2"
MOST_LINES = 60


def code_lines(node: ast.FunctionDef | ast.AsyncFunctionDef, lines: list[str]) -> int:
    """The lines of code of ``node`` in the file whose lines are ``lines``."""
    docstring = set()
    first = node.body[0]
    if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) and isinstance(first.value.value, str):
        docstring = set(range(first.lineno, first.end_lineno + 1))
    start = min([node.lineno] + [decorator.lineno for decorator in node.decorator_list])
    return sum(
        1
        for number in range(start, node.end_lineno + 1)
        if number not in docstring and lines[number - 1].strip() and not lines[number - 1].strip().startswith("#")
    )


def function_lengths(source: str, name: str) -> dict[str, int]:
    """``{"<name>:<line> <function>": its lines of code}`` of every function in ``source``."""
    lines = source.splitlines()
    return {
        f"{name}:{node.lineno} {node.name}": code_lines(node, lines)
        for node in ast.walk(ast.parse(source))
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
    }


def test_the_count_leaves_out_docstrings_comments_and_blank_lines():
    source = '''
@decorated
def f(x):
    """A docstring
    of two lines."""
    # a comment

    y = x + 1
    return y
'''
    assert function_lengths(source, "toy.py") == {"toy.py:3 f": 4}


def test_no_function_is_longer_than_the_limit():
    lengths = {}
    for path in sorted(ROOT.rglob("*.py")):
        lengths.update(function_lengths(path.read_text(), str(path.relative_to(ROOT.parent))))
    assert len(lengths) > 500
    assert {name: count for name, count in lengths.items() if count > MOST_LINES} == {}
