"""A default a docstring states is the default the code has.

The settings dataclasses and the signatures hold the defaults; an ``Args:`` entry that says
``Defaults to ``X``.`` restates one for the reader. This test reads every such entry of the
package's classes, dataclass fields, functions and methods, and compares ``X`` (a Python literal)
with the field's or the parameter's default, so a changed default cannot leave its docstring behind.
An entry whose default is ``None`` standing for something else (``Defaults to ``0.8`` in that
mode``, a list of keys built at run time) states what ``None`` means and is not compared.
"""

from __future__ import annotations

import ast
import dataclasses
import importlib
import inspect
import pkgutil
import re

import torchrl_r2

#: ``name (type): text`` at the start of an ``Args:`` entry.
ENTRY = re.compile(r"^(\s*)(\w+) \([^)]*\):(.*)$")
STATED = re.compile(r"Defaults to\s+``([^`]+)``")
SECTIONS = ("Args:", "Attributes:", "Keyword Args:")


def stated_defaults(doc: str) -> dict[str, str]:
    """``{argument: the literal after "Defaults to"}`` of a Google-style docstring's argument sections."""
    found, entry, indent, inside = {}, None, None, False
    for line in inspect.cleandoc(doc).splitlines():
        if line.strip() in SECTIONS:
            entry, indent, inside = None, None, True
            continue
        if line and not line.startswith(" "):
            inside = False
        match = ENTRY.match(line) if inside else None
        if match and indent in (None, len(match.group(1))):
            entry, indent = match.group(2), len(match.group(1))
            found[entry] = match.group(3)
        elif inside and entry is not None:
            found[entry] += " " + line.strip()
    return {name: stated.group(1) for name, text in found.items() if (stated := STATED.search(text))}


def _defaults(function) -> dict[str, object]:
    try:
        parameters = inspect.signature(function).parameters.values()
    except (TypeError, ValueError):
        return {}
    return {item.name: item.default for item in parameters if item.default is not item.empty}


def documented_objects(module) -> list[tuple[str, str, dict[str, object]]]:
    """``(name, docstring, defaults)`` of each class, method and function that ``module`` defines."""
    found = []
    for obj in vars(module).values():
        if getattr(obj, "__module__", None) != module.__name__:
            continue
        if inspect.isfunction(obj):
            found.append((obj.__qualname__, obj.__doc__, _defaults(obj)))
        elif inspect.isclass(obj):
            if dataclasses.is_dataclass(obj):
                fields = {item.name: item.default for item in dataclasses.fields(obj)}
                defaults = {name: value for name, value in fields.items() if value is not dataclasses.MISSING}
            else:
                defaults = _defaults(obj.__init__)
            found.append((obj.__qualname__, obj.__doc__, defaults))
            found += [
                (f"{obj.__qualname__}.{name}", method.__doc__, _defaults(method))
                for name, method in vars(obj).items()
                if inspect.isfunction(method) and name != "__init__"
            ]
    return [(name, doc, defaults) for name, doc, defaults in found if doc]


def drift(name: str, doc: str, defaults: dict[str, object]) -> tuple[list[str], int]:
    """The entries of ``doc`` whose stated default differs from ``defaults``, and how many were compared."""
    wrong, compared = [], 0
    for argument, text in stated_defaults(doc).items():
        if argument not in defaults:
            continue
        try:
            stated = ast.literal_eval(text)
        except (ValueError, SyntaxError):  # a name (``lambda_continue``'s), not a literal
            continue
        actual = defaults[argument]
        if actual is None and stated is not None:
            continue
        compared += 1
        if stated != actual and not (isinstance(actual, tuple) and list(actual) == stated):
            wrong.append(f"{name}: {argument} says ``{text}``, the default is {actual!r}")
    return wrong, compared


def test_the_reader_finds_a_stale_default():
    def scaled(x, scale=2.0, name="x", keys=None):
        """Scale ``x``.

        Args:
            x (float): The value.
            scale (float, optional): The factor. Defaults to
                ``1.0``.
            name (str, optional): Its name. Defaults to ``"x"``.
            keys (list, optional): Defaults to ``["a"]``, built when ``None``.

        Returns:
            float: ``x * scale``; the default of ``scale`` is 1.0 no more.
        """

    assert stated_defaults(scaled.__doc__) == {"scale": "1.0", "name": '"x"', "keys": '["a"]'}
    assert drift("scaled", scaled.__doc__, _defaults(scaled)) == (["scaled: scale says ``1.0``, the default is 2.0"], 2)


def test_every_stated_default_is_the_default():
    modules = [importlib.import_module(info.name) for info in pkgutil.walk_packages(torchrl_r2.__path__, "torchrl_r2.")]
    wrong, compared = [], 0
    for module in modules:
        for name, doc, defaults in documented_objects(module):
            found, count = drift(f"{module.__name__}.{name}", doc, defaults)
            wrong += found
            compared += count
    assert wrong == []
    assert compared > 250  # the settings dataclasses, the losses, the modules and the builders
