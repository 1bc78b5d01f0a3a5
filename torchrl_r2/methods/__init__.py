"""Representation methods: one module per method, each registering its own :class:`RepresentationMethod`.

A method's module holds everything that differs between R2-Dreamer and its
baselines: the extra networks (projector, decoder or prototype heads), how its
world-model loss is built from its settings and the shared weights, DreamerPro's
per-update EMA step and the pixels-only / augments-itself flags. Its settings
dataclass is in :mod:`torchrl_r2.settings` (the module of the same name), below the
losses, which take their defaults from it. Importing this package registers the
built-in methods, in the order below, which is :func:`method_names`' order (a method
registered later comes after them):

>>> method_names()[:5]
('r2dreamer', 'dreamer', 'infonce', 'dreamerpro', 'none')

A method from outside the package is one module that calls :func:`register_method`
(``docs/extending.md``), named in ``model.method_modules``.
"""

from __future__ import annotations

# isort: off
# Each method's module registers its entry when imported; this order is the registry's.
from torchrl_r2.methods import r2dreamer, dreamer, infonce, dreamerpro, none  # noqa: F401

# isort: on
from torchrl_r2.methods.registry import *  # noqa: F401,F403  (its names are this package's)
from torchrl_r2.methods.registry import __all__  # noqa: F401
