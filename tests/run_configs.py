"""``train_config(**fields)``: a RunConfig from the flat setting names the tests' helpers merge.

The helpers keep one flat dict of settings (``frames=120, eval_every=40``) that each test
updates; :data:`~torchrl_r2.training.saved_configs.FLAT_NAMES` gives each name's recipe path. A
setting without a flat name (one added after the grouped layout) is named by its field, which
one group of the recipe holds (``random_episodes`` is ``eval.random_episodes``).
"""

from __future__ import annotations

import dataclasses

from torchrl_r2.training.run_config import RunConfig
from torchrl_r2.training.saved_configs import FLAT_NAMES


def _path(name: str) -> str:
    if name in FLAT_NAMES:
        return FLAT_NAMES[name]
    default = RunConfig()
    groups = [f.name for f in dataclasses.fields(default) if dataclasses.is_dataclass(getattr(default, f.name))]
    paths = [f"{group}.{name}" for group in groups if hasattr(getattr(default, group), name)]
    if len(paths) != 1:
        raise KeyError(f"train_config: {name!r} is no flat name and a field of {len(paths)} groups {paths}")
    return paths[0]


def train_config(**fields) -> RunConfig:
    """``RunConfig.from_overrides`` of the flat ``fields`` (``frames`` is ``train.steps``, ...)."""
    return RunConfig.from_overrides({_path(name): value for name, value in fields.items()})
