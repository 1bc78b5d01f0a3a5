"""Per-step cells: the compile modes, and where a module keeps the compiled form of its step function.

A module whose update runs one step many times (the RSSM posterior step, the
imagination step, a norm and its activation) exposes that step as a plain method
and asks :func:`get_cell` for a compiled form before each call; the one compile
site, :mod:`torchrl_r2.regional_compile` (which only :func:`torchrl_r2.make_agent`
imports), finds those modules and stores the compiled steps with :func:`set_cell`.
This module imports nothing of the package, so the modules and the compile site
both build on it without importing each other.

A cell lives in the owner's ``__dict__``, outside the module's attributes: a
function, not a submodule or state, so state dicts and ``.to()`` ignore it, and a
pickled or deep-copied module carries ``None`` in its place (compiled code cannot
leave its process), so it runs the eager step there.
"""

from __future__ import annotations

from collections.abc import Callable

from torch import nn

__all__ = ["COMPILE_MODES", "get_cell", "resolve_compile_mode", "set_cell"]

#: ``train.compile`` values: eager, per-step cells, the whole update.
COMPILE_MODES = ("off", "regional", "full")


def resolve_compile_mode(value, name: str = "compile") -> str:
    """The compile mode of a setting: one of :data:`COMPILE_MODES`; ``True`` is ``"full"``, ``False`` ``"off"``.

    Args:
        value (str or bool): ``"off"``, ``"regional"``, ``"full"`` or a bool (the old setting).
        name (str, optional): The option's name in the error. Defaults to ``"compile"``.

    Returns:
        The mode, a str.

    Examples:
        >>> from torchrl_r2.cells import resolve_compile_mode
        >>> resolve_compile_mode(True), resolve_compile_mode("regional")
        ('full', 'regional')
    """
    if value is True:
        return "full"
    if value is False:
        return "off"
    if isinstance(value, str) and value in COMPILE_MODES:
        return value
    raise ValueError(
        f"{name} must be one of {COMPILE_MODES} (or a bool: True means 'full', False 'off'); got {value!r}."
    )


def _key(step: str) -> str:
    return f"_compiled_{step}"


def get_cell(owner: nn.Module, step: str) -> Callable | None:
    """The compiled form of ``owner``'s step method ``step`` that the compile site stored, or ``None``.

    Args:
        owner (nn.Module): The module that runs the step.
        step (str): The step method's name (``"posterior_step"``).

    Examples:
        >>> import torch
        >>> from torchrl_r2.cells import get_cell, set_cell
        >>> layer = torch.nn.Linear(2, 2)
        >>> set_cell(layer, "forward", layer.forward)
        >>> get_cell(layer, "forward") is not None, "forward" in dict(layer.named_children())
        (True, False)
        >>> set_cell(layer, "forward", None)
        >>> get_cell(layer, "forward") is None
        True
    """
    return owner.__dict__.get(_key(step))


def set_cell(owner: nn.Module, step: str, function: Callable | None) -> None:
    """Store ``function`` (usually ``torch.compile`` of the step) as ``owner``'s cell of ``step``; ``None`` drops it.

    Args:
        owner (nn.Module): The module that runs the step.
        step (str): The step method's name.
        function (callable or None): What :func:`get_cell` calls from now on (wrapped so that a
            pickled or deep-copied owner carries ``None`` instead).

    Examples:
        >>> import torch
        >>> norm = torch.nn.LayerNorm(4)
        >>> set_cell(norm, "forward", torch.compile(norm.forward, dynamic=False))  # compiled on first call
        >>> set_cell(norm, "forward", None)  # dropped: the eager step again
        >>> get_cell(norm, "forward") is None
        True
    """
    if function is None:
        owner.__dict__.pop(_key(step), None)
    else:
        owner.__dict__[_key(step)] = _Cell(function)


class _Cell:
    """A stored cell: called like its function; pickled (another process, ``deepcopy``) as ``None``.

    A compiled function belongs to the process that compiled it and cannot be pickled. A module
    sent to another process (the ``train.collection=async`` collector's policy) therefore arrives
    without its cells and runs the eager step there, since :func:`get_cell` then returns ``None``.
    """

    __slots__ = ("function",)

    def __init__(self, function: Callable):
        self.function = function

    def __call__(self, *args, **kwargs):
        return self.function(*args, **kwargs)

    def __reduce__(self):
        return (_no_cell, ())


def _no_cell() -> None:
    return None
