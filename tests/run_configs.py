"""``train_config(**fields)``: a TrainConfig from the flat setting names the tests' helpers merge.

The helpers keep one flat dict of settings (``frames=120, eval_every=40``) that each test
updates; :data:`~torchrl_r2.training.run_config.FLAT_NAMES` gives each name's recipe path.
"""
from __future__ import annotations

from torchrl_r2.training.run_config import FLAT_NAMES, TrainConfig


def train_config(**fields) -> TrainConfig:
    """``TrainConfig.from_overrides`` of the flat ``fields`` (``frames`` is ``train.steps``, ...)."""
    return TrainConfig.from_overrides({FLAT_NAMES[name]: value for name, value in fields.items()})
