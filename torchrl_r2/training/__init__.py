"""The training recipe: run configuration, replay, evaluation, checkpoints and the loop.

The names below load on first use: importing a module of this package (the run
settings, the checkpoint readers) loads that module and what it needs, not the loop.
"""

from __future__ import annotations

__all__ = [
    "LOGGER_BACKENDS",
    "CheckpointSettings",
    "EvalSettings",
    "LoggerSettings",
    "RunEnvSettings",
    "RunConfig",
    "TrainSettings",
    "Trainer",
]

_RUN_SETTINGS = ("CheckpointSettings", "EvalSettings", "LoggerSettings", "RunEnvSettings", "TrainSettings")


def __getattr__(name: str):
    if name == "Trainer":
        from torchrl_r2.training.trainer import Trainer

        return Trainer
    if name in ("RunConfig", "LOGGER_BACKENDS"):
        from torchrl_r2.training import run_config

        return getattr(run_config, name)
    if name in _RUN_SETTINGS:
        from torchrl_r2.training import run_settings

        return getattr(run_settings, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
