"""Tests for torchrl_r2.envs.make_env, MemoryMazeEnv, MEMORY_MAZE_TASKS and the Memory Maze suite entry.

Each Memory Maze build costs about 1.4 s and each reset about 1.2 s here (a new maze
is compiled), a step about 25 ms, so the tests share envs where they can.
"""

from __future__ import annotations

import functools
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402
import torchrl  # noqa: E402,F401  (torchrl before memory_maze / dm_control: the other order segfaults)
from torchrl.data import Categorical, OneHot  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

pytest.importorskip("memory_maze")  # also needs gym==0.26.2: memory_maze re-raises its ImportError

from memory_maze import tasks  # noqa: E402

from torchrl_r2 import R2DreamerConfig  # noqa: E402
from torchrl_r2.envs import MEMORY_MAZE_TASKS, SUITES, make_env, suite_of  # noqa: E402
from torchrl_r2.envs.dmc import DMC_TASKS, is_dmc_task  # noqa: E402
from torchrl_r2.envs.memory_maze import MemoryMazeEnv, is_memory_maze_task  # noqa: E402
from torchrl_r2.modules import DreamerV3OneHotActor  # noqa: E402
from torchrl_r2.training import RunConfig, RunEnvSettings, Trainer  # noqa: E402

ACTIONS = [1, 1, 2, 5, 0, 3, 4, 1]  # forward, forward, left, forward-right, noop, right, forward-left, forward


def _one_hot(index: int) -> torch.Tensor:
    return torch.nn.functional.one_hot(torch.tensor(index), 6).bool()


def _chw(image: np.ndarray) -> torch.Tensor:
    # (H, W, 3) -> (3, H, W)
    return torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1)))


def _frames(env, actions) -> list[torch.Tensor]:
    """The reset frame, then one frame per one-hot action, of a ``make_env`` env."""
    td = env.reset()
    return [td["pixels"], *_step_frames(env, td, actions)]


def _step_frames(env, td, actions) -> list[torch.Tensor]:
    """One frame per one-hot action, stepping on from ``td`` (updated in place to the last step)."""
    frames = []
    for index in actions:
        td["action"] = _one_hot(index)
        td.update(env.step(td)["next"])
        frames.append(td["pixels"].clone())
    return frames


@pytest.fixture(scope="module")
def env_seed_3():
    env = make_env("memory_maze_9x9", seed=3, image_size=32, time_limit=50)
    yield env
    env.close()


class TestSuiteEntry:
    def test_entry_and_defaults(self):
        suite = SUITES["memorymaze"]
        assert (
            suite.tasks
            == MEMORY_MAZE_TASKS
            == ("memory_maze_9x9", "memory_maze_11x11", "memory_maze_13x13", "memory_maze_15x15")
        )
        # One Memory Maze step per agent step, 2000-step episodes: the authors' data (module docstring).
        assert (suite.time_limit, suite.action_repeat, suite.observation_keys) == (2000, 1, ("pixels",))
        assert not suite.extras
        train = RunConfig(env=RunEnvSettings(task="memory_maze_15x15"))
        assert (train.env.time_limit, train.env.action_repeat) == (2000, 1)

    @pytest.mark.parametrize("task", [*MEMORY_MAZE_TASKS, "memorymaze_9x9", "memorymaze_15x15"])
    def test_only_memory_maze_claims_its_names(self, task):
        assert suite_of(task).name == "memorymaze"
        assert not is_dmc_task(task)
        assert [suite.name for suite in SUITES.values() if suite.claims(task)] == ["memorymaze"]

    @pytest.mark.parametrize("task", ["walker_walk", "point_mass_easy", "reacher_subtle", "assembly"])
    def test_it_claims_no_other_suite_name(self, task):
        assert not SUITES["memorymaze"].claims(task)
        assert suite_of(task).name != "memorymaze"

    def test_listed_names_stay_disjoint(self):
        for suite in SUITES.values():
            for task in suite.tasks:
                assert suite_of(task) is suite, task
        assert not any(is_memory_maze_task(task) for task in DMC_TASKS)

    def test_unknown_sizes_and_state_vectors_are_refused(self):
        with pytest.raises(ValueError, match="did you mean 'memory_maze_9x9'"):
            suite_of("memory_maze_9x8")
        with pytest.raises(ValueError, match=r"Memory Maze \('memory_maze_9x9'\) has no state vector"):
            make_env("memory_maze_9x9", from_pixels=False)
        with pytest.raises(ValueError, match="task 'memory_maze_10x10' is in no suite"):
            make_env("memory_maze_10x10")

    def test_missing_gym_names_the_extra(self, monkeypatch):
        import importlib.util

        find_spec = importlib.util.find_spec
        monkeypatch.setattr(importlib.util, "find_spec", lambda name: None if name == "gym" else find_spec(name))
        with pytest.raises(ImportError, match=r"gym==0\.26\.2.*pip install 'torchrl-r2\[memorymaze\]'"):
            make_env("memory_maze_9x9")


class TestMemoryMazeEnv:
    def test_specs_keys_and_dtypes(self, env_seed_3):
        env = env_seed_3
        check_env_specs(env)
        assert isinstance(env.base_env.action_spec, Categorical) and env.base_env.action_spec.n == 6
        assert isinstance(env.action_spec, OneHot) and env.action_spec.shape == (6,)
        pixels = env.observation_spec["pixels"]
        assert pixels.shape == (3, 32, 32) and pixels.dtype == torch.uint8
        assert "observation" not in env.observation_spec.keys()
        td = env.rand_step(env.reset())
        assert sorted(td["next"].keys()) == ["done", "is_init", "pixels", "reward", "terminated", "truncated"]
        assert td["next", "reward"].dtype == torch.float32 and td["next", "pixels"].dtype == torch.uint8
        assert td["pixels"].float().std() > 0

    def test_frames_are_the_tasks_own_images(self):
        # The default suite settings (action repeat 1): one task step per agent step, its 'image' in CHW.
        env = make_env("memory_maze_9x9", seed=5)
        raw = tasks.memory_maze_9x9(seed=5)
        try:
            ours = _frames(env, ACTIONS)
            theirs = [_chw(raw.reset().observation["image"])]
            theirs += [_chw(raw.step(index).observation["image"]) for index in ACTIONS]
            assert ours[0].shape == (3, 64, 64)
            for step, (a, b) in enumerate(zip(ours, theirs)):
                assert torch.equal(a, b), f"frame {step} differs"
        finally:
            env.close()
            raw.close()

    def test_suite_time_limit_truncates(self):
        rollout = make_env("memory_maze_9x9", seed=1, image_size=16, time_limit=5).rollout(20)
        assert rollout.shape == (5,)
        assert rollout["next", "truncated"].squeeze(-1).tolist() == [False] * 4 + [True]
        assert not rollout["next", "terminated"].any()

    def test_the_tasks_own_episode_end_is_a_truncation(self):
        # A 2-second Memory Maze (8 steps at 4 Hz) through memory_maze's own builder: its last
        # step is a dm_env LAST step with discount 1, which is a truncation.
        short = functools.partial(tasks._memory_maze, 9, 3, 2.0)
        raw = short(seed=0, camera_resolution=16)
        raw.reset()
        steps = [raw.step(1) for _ in range(8)]
        assert [s.last() for s in steps] == [False] * 7 + [True] and steps[-1].discount == 1.0
        raw.close()
        env = MemoryMazeEnv(short, image_size=16)  # the suite's 2000-step limit is not reached
        rollout = env.rollout(20)
        assert rollout.shape == (8,) and rollout["next", "truncated"][-1].item()
        assert not rollout["next", "terminated"].any() and not rollout["next", "truncated"][:-1].any()
        env.close()

    def test_seeding_reproduces_the_maze(self, env_seed_3):
        # Other tests have used the fixture: set_seed(3) rebuilds it, and the episodes start over.
        env_seed_3.set_seed(3)
        ours = _frames(env_seed_3, ACTIONS[:4])
        other = make_env("memory_maze_9x9", seed=4, image_size=32, time_limit=50)
        try:
            different = _frames(other, ACTIONS[:4])
            assert not torch.equal(ours[0], different[0])  # another maze
            other.set_seed(3)
            again = _frames(other, ACTIONS[:4])
            assert all(torch.equal(a, b) for a, b in zip(ours, again))
        finally:
            other.close()

    def test_action_repeat_is_honoured(self):
        # action_repeat=2 applies each action for two task steps, sums the rewards and shows the last image.
        env = make_env("memory_maze_9x9", seed=7, image_size=32, action_repeat=2)
        raw = tasks.memory_maze_9x9(seed=7, camera_resolution=32)
        try:
            assert env.base_env.action_repeat == 2 and env.base_env.max_agent_steps == 1000
            td = env.reset()
            raw.reset()
            for index in ACTIONS[:4]:
                td["action"] = _one_hot(index)
                out = env.step(td)["next"]
                first, second = raw.step(index), raw.step(index)
                assert torch.equal(out["pixels"], _chw(second.observation["image"]))
                assert out["reward"].item() == pytest.approx(first.reward + second.reward)
                td = out
        finally:
            env.close()
            raw.close()

    def test_the_task_end_stops_a_repeat(self):
        env = MemoryMazeEnv(functools.partial(tasks._memory_maze, 9, 3, 2.0), image_size=16, action_repeat=3)
        rollout = env.rollout(20)  # 8 task steps: 3 + 3 + 2
        assert rollout.shape == (3,) and rollout["next", "truncated"].squeeze(-1).tolist() == [False, False, True]
        env.close()

    def test_bad_task_builder(self):
        with pytest.raises(ValueError, match=r"\(image_size, image_size, 3\) = \(32, 32, 3\)"):
            MemoryMazeEnv(lambda seed, camera_resolution: tasks.memory_maze_9x9(seed=seed), image_size=32)


def test_next_to_metaworld_in_one_process():
    """Both suites import, build, step and render in one process, and neither changes the other's frames."""
    pytest.importorskip("metaworld")
    actions = [np.full(4, 0.5, np.float32), np.full(4, -0.5, np.float32)]

    def metaworld_frames():
        env = make_env("reach-v3", seed=0, time_limit=20)
        td = env.reset()
        frames = [td["pixels"]]
        for action in actions:
            td["action"] = torch.from_numpy(action)
            td = env.step(td)["next"]
            frames.append(td["pixels"])
        env.close()
        return frames

    before = metaworld_frames()
    maze = make_env("memory_maze_9x9", seed=5, image_size=32)
    raw = tasks.memory_maze_9x9(seed=5, camera_resolution=32)
    try:
        td = maze.reset()
        maze_frames = [td["pixels"], *_step_frames(maze, td, ACTIONS[:2])]
        after = metaworld_frames()  # a Meta-World env built, stepped and closed in the middle of the episode
        maze_frames += _step_frames(maze, td, ACTIONS[2:5])
        expected = [_chw(raw.reset().observation["image"])]
        expected += [_chw(raw.step(index).observation["image"]) for index in ACTIONS[:5]]
    finally:
        maze.close()
        raw.close()
    assert all(torch.equal(a, b) for a, b in zip(before, after))
    assert all(frame.float().std() > 0 for frame in before + maze_frames)
    assert all(torch.equal(a, b) for a, b in zip(maze_frames, expected))


@pytest.mark.slow  # the one-hot actor's Trainer run is fast in tests/envs/test_atari.py and the Crafter runs
def test_trainer_runs_on_memory_maze(tmp_path, smoke_train_config):
    """A few hundred frames of the whole loop on memory_maze_9x9: one-hot actor, updates, evaluations."""
    model = R2DreamerConfig(size="tiny", imagination_horizon=3, warmup_updates=0, lr=1e-3)
    train = smoke_train_config(
        "memory_maze_9x9",
        tmp_path,
        image_size=16,
        time_limit=60,
        frames=200,
        train_ratio=8,
        eval_every=200,
        final_episodes=1,
        random_baseline=True,
        random_episodes=2,  # pixels only: the baseline renders
        log_every=100,
        checkpoint_every=1000,
    )
    assert train.env.action_repeat == 1
    trainer = Trainer(model, train)
    summary = trainer.run()
    assert isinstance(trainer.agent.nets.actor, DreamerV3OneHotActor)
    assert trainer.agent.nets.action_space.sizes == (6,)
    assert summary["frames"] >= 200 and summary["updates"] > 0 and summary["episodes"] >= 3
    assert (len(summary["final_eval"]["returns"]), len(summary["random_baseline"]["returns"])) == (1, 2)
    assert all(torch.isfinite(p).all() for p in trainer.agent.nets.parameters())


@pytest.mark.slow
def test_a_full_9x9_episode_ends_at_the_tasks_own_limit():
    """memory_maze_9x9 ends itself after 1000 steps (250 s at 4 Hz), before the suite's 2000: truncated."""
    env = make_env("memory_maze_9x9", seed=2, image_size=16)
    try:
        rollout = env.rollout(2500)
        assert rollout.shape == (1000,)
        assert rollout["next", "truncated"][-1].item() and not rollout["next", "terminated"].any()
    finally:
        env.close()
