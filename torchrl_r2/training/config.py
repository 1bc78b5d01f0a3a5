"""Deprecated: the run configuration moved to :mod:`torchrl_r2.training.run_config`.

This module re-exports its names for one release and warns on import.
"""
from __future__ import annotations

import warnings

from torchrl_r2.training.run_config import (  # noqa: F401
    COLLECTION_MODES,
    ENV_BACKENDS,
    LOGGER_BACKENDS,
    TrainConfig,
    check_device,
    configs_from_dict,
    recipe_defaults,
    recipe_keys,
)

__all__ = [
    "TrainConfig",
    "COLLECTION_MODES",
    "ENV_BACKENDS",
    "LOGGER_BACKENDS",
    "check_device",
    "configs_from_dict",
    "recipe_defaults",
    "recipe_keys",
]

warnings.warn(
    "torchrl_r2.training.config is deprecated; import from torchrl_r2.training.run_config.",
    DeprecationWarning,
    stacklevel=2,
)
