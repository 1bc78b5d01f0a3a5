"""The training recipe: run configuration, replay, evaluation, checkpoints and the loop."""
from __future__ import annotations

from torchrl_r2.training.run_config import LOGGER_BACKENDS, TrainConfig
from torchrl_r2.training.run_settings import (
    CheckpointSettings,
    EvalSettings,
    LoggerSettings,
    RunEnvSettings,
    TrainSettings,
)
from torchrl_r2.training.trainer import Trainer

__all__ = [
    "LOGGER_BACKENDS",
    "CheckpointSettings",
    "EvalSettings",
    "LoggerSettings",
    "RunEnvSettings",
    "TrainConfig",
    "TrainSettings",
    "Trainer",
]
