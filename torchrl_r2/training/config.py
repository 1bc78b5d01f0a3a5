"""Deprecated: the run configuration moved to :mod:`torchrl_r2.training.run_config`.

Its names answer from here for one release, each with a ``DeprecationWarning`` when it is used.
"""
from __future__ import annotations

import importlib
import warnings

_MOVED = (
    "TrainConfig",
    "COLLECTION_MODES",
    "ENV_BACKENDS",
    "LOGGER_BACKENDS",
    "check_device",
    "configs_from_dict",
    "recipe_defaults",
    "recipe_keys",
)


def __getattr__(name: str):
    if name not in _MOVED:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    warnings.warn(
        f"torchrl_r2.training.config.{name} is deprecated; import it from torchrl_r2.training.run_config.",
        DeprecationWarning,
        stacklevel=2,
    )
    return getattr(importlib.import_module("torchrl_r2.training.run_config"), name)
