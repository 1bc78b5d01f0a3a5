"""The training recipe: run configuration, replay, evaluation, checkpoints and the loop."""
from __future__ import annotations

from torchrl_r2.training.config import LOGGER_BACKENDS, TrainConfig
from torchrl_r2.training.trainer import Trainer

__all__ = ["LOGGER_BACKENDS", "TrainConfig", "Trainer"]
