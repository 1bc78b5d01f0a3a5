"""Representation methods: one module per method, each registering its own :class:`RepresentationMethod`.

A method's module holds everything that differs between R2-Dreamer and its
baselines: the extra networks (projector, decoder or prototype heads), how its
world-model loss is built from its settings and the shared weights, DreamerPro's
per-update EMA step and the pixels-only / augments-itself flags. Its settings
dataclass sits next to its loss (:mod:`torchrl_r2.objectives`), which takes its
defaults from it. The package root imports the five built-in modules, in the order
below, so importing ``torchrl_r2`` registers them; a new method is one module that
calls :func:`register_method` (``docs/extending.md``).

========================  ================  =====================  ==================
``rep_loss``              heads             settings               updater
========================  ================  =====================  ==================
``"r2dreamer"``           projector         ``barlow_twins``
``"dreamer"``             decoder           ``reconstruction``
``"infonce"``             projector         ``infonce``
``"dreamerpro"``          prototype heads   ``dreamer_pro``        EMA target encoder
``"none"``
========================  ================  =====================  ==================

This package's own import is light (the registry only), so that the config reads
the registered settings without importing the losses.
"""
from __future__ import annotations

from torchrl_r2.methods.registry import (
    Head,
    RepresentationMethod,
    get_method,
    method_names,
    method_settings,
    register_method,
    unregister_method,
)

__all__ = [
    "Head",
    "RepresentationMethod",
    "get_method",
    "method_names",
    "method_settings",
    "register_method",
    "unregister_method",
]
