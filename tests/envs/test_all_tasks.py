"""Every task of every suite builds, resets, steps and renders (slow: one env per task)."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
import torch  # noqa: E402
import torchrl  # noqa: E402,F401  (torchrl before dm_control / metaworld)

pytest.importorskip("dm_control")

from torchrl_r2.envs import (  # noqa: E402
    ATARI100K_TASKS,
    CRAFTER_TASKS,
    DMC_SUBTLE_TASKS,
    DMC_TASKS,
    MEMORY_MAZE_TASKS,
    METAWORLD_TASKS,
    make_env,
)


def _check_task(task: str, *, success: bool) -> None:
    env = make_env(task, image_size=32, seed=1)
    try:
        first = env.reset()
        assert first["pixels"].shape == (3, 32, 32) and first["pixels"].dtype == torch.uint8
        data = env.rand_step(first)
        pixels = data["next", "pixels"]
        assert pixels.shape == (3, 32, 32) and pixels.dtype == torch.uint8
        assert pixels.float().std() > 0, f"{task}: blank frame"
        assert data["next", "reward"].dtype == torch.float32 and torch.isfinite(data["next", "reward"]).all()
        assert not data["next", "done"].any()
        assert ("success" in data["next"].keys()) == success
    finally:
        env.close()


@pytest.mark.slow
@pytest.mark.parametrize("task", DMC_TASKS + DMC_SUBTLE_TASKS)
def test_every_dmc_task_builds_steps_and_renders(task):
    _check_task(task, success=False)


@pytest.mark.slow
@pytest.mark.parametrize("task", METAWORLD_TASKS)
def test_every_metaworld_task_builds_steps_and_renders(task):
    pytest.importorskip("metaworld")
    _check_task(task, success=True)


@pytest.mark.slow
@pytest.mark.parametrize("task", CRAFTER_TASKS)
def test_every_crafter_task_builds_steps_and_renders(task):
    pytest.importorskip("crafter")
    _check_task(task, success=False)
    env = make_env(task, image_size=32, seed=1)
    env.reset()
    assert env.base_env.render().shape == (32, 32, 3)


@pytest.mark.slow
@pytest.mark.parametrize("task", ATARI100K_TASKS)
def test_every_atari_game_builds_steps_and_renders(task):
    pytest.importorskip("ale_py")
    _check_task(task, success=False)


@pytest.mark.slow
@pytest.mark.parametrize("task", MEMORY_MAZE_TASKS)
def test_every_memory_maze_task_builds_steps_and_renders(task):
    pytest.importorskip("memory_maze")
    _check_task(task, success=False)
