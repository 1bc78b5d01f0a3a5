"""Deprecated (one release): the method registry is :mod:`torchrl_r2.methods` now.

The names below import as before; :func:`~torchrl_r2.validation.check_registration`
moved to :mod:`torchrl_r2.validation`. The read-only views ``METHODS``,
``REP_LOSSES``, ``MODEL_LOSSES`` and ``MODEL_UPDATERS`` are gone: use
:func:`~torchrl_r2.methods.method_names` and :func:`~torchrl_r2.methods.get_method`.
"""
from __future__ import annotations

from torchrl_r2.methods.registry import (  # noqa: F401  (the old import paths)
    Head,
    RepresentationMethod,
    get_method,
    register_method,
    unregister_method,
)
from torchrl_r2.validation import check_registration  # noqa: F401

__all__: list[str] = []  # documented under torchrl_r2.methods and torchrl_r2.validation
