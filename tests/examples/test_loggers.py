from __future__ import annotations

import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
import torchrl  # noqa: E402,F401  (torchrl before dm_control)

pytest.importorskip("dm_control")

from run_configs import train_config  # noqa: E402
from torchrl_r2 import R2DreamerConfig  # noqa: E402
from torchrl_r2.training import Trainer  # noqa: E402


def _trainer(tmp_path, logger, **extra):
    train = train_config(
        task="cartpole_balance",
        from_pixels=False,
        frames=2,
        num_envs=1,
        eval_episodes=1,
        replay_capacity=100,
        batch_length=8,
        logger=logger,
        run_dir=str(tmp_path),
        progress=False,
        **extra,
    )
    return Trainer(R2DreamerConfig(size="tiny"), train)


class TestLoggers:
    def test_tensorboard(self, tmp_path):
        pytest.importorskip("tensorboard")
        trainer = _trainer(tmp_path, "tensorboard")
        trainer.logger.log_scalar("x", 1.0, step=0)
        trainer.logger.experiment.flush()
        assert list(tmp_path.rglob("events.out.tfevents*"))

    def test_wandb_offline_needs_no_network(self, tmp_path, monkeypatch):
        pytest.importorskip("wandb")
        monkeypatch.setenv("WANDB_DIR", str(tmp_path))
        monkeypatch.setenv("WANDB_SILENT", "true")
        trainer = _trainer(tmp_path, "wandb", wandb_mode="offline")
        trainer.logger.log_scalar("x", 1.0, step=0)
        trainer.logger.experiment.finish()
        assert list(tmp_path.rglob("offline-run-*"))

    def test_none(self, tmp_path):
        assert _trainer(tmp_path, "none").logger is None
