"""Fixtures shared by the test files."""
from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

#: The TrainConfig fields every short smoke run of the Trainer shares: one env, small batches
#: and replay, one evaluation episode, no videos, one thread, no progress bar.
SMOKE_RUN = dict(
    num_envs=1,
    steps_per_collect=10,
    batch_size=2,
    batch_length=8,
    replay_capacity=1000,
    eval_episodes=1,
    video_every=0,
    threads=1,
    progress=False,
)


@pytest.fixture(scope="session")
def smoke_train_config() -> Callable:
    """``smoke_train_config(task, run_dir, **fields) -> TrainConfig``: :data:`SMOKE_RUN` plus ``fields``."""
    from run_configs import train_config

    def make(task: str, run_dir: str | Path, **fields):
        return train_config(task=task, run_dir=str(run_dir), **{**SMOKE_RUN, **fields})

    return make
