"""Tests for torchrl_r2.envs.make_env, METAWORLD_TASKS, make_env and episode_success."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402
import torchrl  # noqa: E402,F401  (torchrl before metaworld: the other order segfaults)
from torchrl.envs.utils import check_env_specs, step_mdp  # noqa: E402

metaworld = pytest.importorskip("metaworld")

from gymnasium.spaces import Box  # noqa: E402

from torchrl_r2.envs import METAWORLD_TASKS, make_env  # noqa: E402
from torchrl_r2.envs.metaworld import MetaWorldEnv, is_metaworld_task, metaworld_task_name  # noqa: E402
from torchrl_r2.training.eval import episode_success, first_episode_mask  # noqa: E402


class _ScriptedTaskEnv:
    """Meta-World stand-in: frame ``i`` gives reward ``i + 1`` and ``success[i % len(success)]``."""

    observation_space = Box(-np.inf, np.inf, (39,), dtype=np.float64)
    action_space = Box(-1.0, 1.0, (4,), dtype=np.float32)

    def __init__(self, success: list[bool]):
        self.success = success
        self.frame = 0
        self.actions = []

    def seed(self, seed):
        return [seed]

    def reset(self):
        self.frame = 0
        return np.zeros(39), {}

    def step(self, action):
        self.actions.append(np.array(action))
        success = self.success[self.frame % len(self.success)]
        self.frame += 1
        truncated = self.frame >= self.max_path_length
        state = np.full(39, self.frame, dtype=np.float64)
        return state, self.frame, False, truncated, {"success": float(success)}

    def close(self):
        pass


def _reference_frame(env) -> np.ndarray:
    """The reference's frame: gymnasium's default renderer (depth read-back, reflections on), flipped."""
    task_env = env.base_env.task_env
    renderer = task_env.mujoco_renderer
    renderer.width = renderer.height = env.base_env.image_size
    renderer.camera_id = task_env.model.camera("corner2").id
    renderer._get_viewer("rgb_array").make_context_current()
    return np.flip(renderer.render("rgb_array"), 0)


def _close_reference_renderer(env) -> None:
    """Frees gymnasium's viewer under its own context.

    gymnasium's close leaves the ``MjrContext`` to the garbage collector, which would
    free its GL object ids in whatever context is current then (another env's).
    """
    renderer = env.base_env.task_env.mujoco_renderer
    viewer = renderer._viewers.pop("rgb_array")
    viewer.make_context_current()
    viewer.con.free()
    viewer.close()
    renderer.viewer = None


@pytest.fixture(scope="module")
def pixel_env():
    env = make_env("assembly", image_size=64)
    yield env
    env.close()


@pytest.fixture(scope="module")
def reach_task_env():
    """A bare Meta-World task env (what make_env wraps), for direct MetaWorldEnv tests."""
    benchmark = metaworld.MT1("reach-v3", seed=0)
    task_env = benchmark.train_classes["reach-v3"]()
    task_env.set_task(benchmark.train_tasks[0])
    task_env.seed(0)
    yield task_env
    task_env.close()


@pytest.fixture(scope="module")
def state_env():
    env = make_env("reach-v3", from_pixels=False)  # through the factory, Meta-World's defaults
    yield env
    env.close()


class TestTaskNames:
    def test_fifty_tasks_are_the_mt1_tasks(self):
        assert len(METAWORLD_TASKS) == len(set(METAWORLD_TASKS)) == 50
        assert set(METAWORLD_TASKS) == set(metaworld.MT1.ENV_NAMES)
        assert METAWORLD_TASKS[0] == "assembly-v3" and METAWORLD_TASKS[-1] == "window-close-v3"

    def test_short_and_full_names(self):
        assert metaworld_task_name("assembly") == metaworld_task_name("assembly-v3") == "assembly-v3"

    @pytest.mark.parametrize("task", ["assembly-v2", "walker_walk", "pick"])
    def test_unknown_task(self, task):
        with pytest.raises(ValueError, match=f"Meta-World MT1 task .*got '{task}'.*window-close-v3"):
            metaworld_task_name(task)

    def test_families_do_not_overlap(self):
        suite = pytest.importorskip("dm_control.suite")

        dmc = [f"{domain}_{name}" for domain, name in suite.ALL_TASKS]
        assert not any(is_metaworld_task(task) for task in dmc)
        assert all(is_metaworld_task(task) for task in METAWORLD_TASKS)

    def test_make_env_builds_metaworld(self, state_env):
        assert isinstance(state_env.base_env, MetaWorldEnv)
        assert state_env.base_env.max_agent_steps == 250 and state_env.base_env.action_repeat == 2

    def test_make_env_near_miss_gets_the_metaworld_error(self):
        with pytest.raises(ValueError, match="Meta-World MT1 task"):
            make_env("assembly-v2")


class TestPixels:
    def test_specs_and_output(self, pixel_env):
        check_env_specs(pixel_env)
        td = pixel_env.rand_step(pixel_env.reset())
        assert td["pixels"].dtype == torch.uint8 and td["pixels"].shape == (3, 64, 64)
        assert td["next", "pixels"].shape == (3, 64, 64)
        assert td["next", "reward"].dtype == torch.float32 and td["next", "reward"].shape == (1,)
        for key in ("done", "terminated", "truncated", "success"):
            assert td["next", key].dtype == torch.bool and td["next", key].shape == (1,)
        assert td["is_init"].item() and not td["next", "is_init"].item()
        assert not td["success"].item()  # reset
        assert pixel_env.action_spec.shape == (4,)

    def test_frames_equal_the_reference_renderer(self, pixel_env):
        pixel_env.reset()
        frames = [pixel_env.base_env.render().copy()]
        references = [_reference_frame(pixel_env)]
        for _ in range(2):
            pixel_env.rand_step()
            frames.append(pixel_env.base_env.render().copy())
            references.append(_reference_frame(pixel_env))
        _close_reference_renderer(pixel_env)
        for frame, reference in zip(frames, references):
            np.testing.assert_array_equal(frame, reference)
        # The arm moved: the frames are not all the same.
        assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).sum() > 0

    def test_step_pixels_are_the_rendered_frame(self, pixel_env):
        td = pixel_env.rand_step(pixel_env.reset())
        frame = pixel_env.base_env.render()
        torch.testing.assert_close(td["next", "pixels"], torch.from_numpy(frame.transpose(2, 0, 1).copy()))

    def test_one_render_and_two_simulator_steps_per_agent_step(self, pixel_env, monkeypatch):
        base = pixel_env.base_env
        counts = {"render": 0, "step": 0}
        render, step = base._renderer.render, base.task_env.step

        def counting_render(data):
            counts["render"] += 1
            return render(data)

        def counting_step(action):
            counts["step"] += 1
            return step(action)

        monkeypatch.setattr(base._renderer, "render", counting_render)
        monkeypatch.setattr(base.task_env, "step", counting_step)
        pixel_env.rollout(4)
        assert counts == {"render": 1 + 4, "step": 2 * 4}


class TestEpisodes:
    def test_truncation_at_250_agent_steps_and_auto_reset(self, state_env):
        rollout = state_env.rollout(300, break_when_any_done=False)
        assert rollout["next", "truncated"].squeeze(-1).nonzero().squeeze(-1).tolist() == [249]
        assert not rollout["next", "terminated"].any()
        assert rollout["is_init"].squeeze(-1).nonzero().squeeze(-1).tolist() == [0, 250]
        assert rollout["observation"].shape == (300, 39) and rollout["observation"].dtype == torch.float32

    def test_time_limit_beyond_metaworlds_500_frames(self, reach_task_env):
        env = MetaWorldEnv(reach_task_env, from_pixels=False, time_limit=600)
        truncated = env.rollout(300, break_when_any_done=False)["next", "truncated"].squeeze(-1)
        assert truncated.nonzero().squeeze(-1).tolist() == [299]

    def test_success_is_ored_over_repeats_and_rewards_summed(self):
        task_env = _ScriptedTaskEnv([False, True, False, False])
        env = MetaWorldEnv(task_env, from_pixels=False, action_repeat=2, time_limit=8)
        rollout = env.rollout(4)
        # frames (1, 2), (3, 4), ...: success on frame 2 only of every 4
        assert rollout["next", "success"].squeeze(-1).tolist() == [True, False, True, False]
        assert rollout["next", "reward"].squeeze(-1).tolist() == [1 + 2, 3 + 4, 5 + 6, 7 + 8]
        # success does not end the episode: only the time limit does
        assert rollout["next", "done"].squeeze(-1).tolist() == [False, False, False, True]
        assert not rollout["next", "terminated"].any()
        assert len(task_env.actions) == 8
        np.testing.assert_array_equal(task_env.actions[0], rollout["action"][0].numpy())

    @pytest.mark.filterwarnings("ignore:Constant.s. may be too high:UserWarning")
    def test_real_success_signal(self, state_env):
        # The scripted expert reaches the goal: success appears, and the episode goes on.
        from metaworld.policies import SawyerReachV3Policy

        env = state_env
        expert = SawyerReachV3Policy()
        td = env.reset()
        successes, done = [], []
        for _ in range(60):
            action = expert.get_action(td["observation"].numpy().astype(np.float64))
            td["action"] = torch.as_tensor(action, dtype=torch.float32).clamp(-1, 1)
            td = env.step(td)
            successes.append(td["next", "success"].item())
            done.append(td["next", "done"].item())
            td = step_mdp(td)
        assert any(successes) and not any(done)


class TestSeeding:
    @staticmethod
    def _positions(env, resets: int) -> np.ndarray:
        """Object/goal positions drawn at each of ``resets`` resets, ``(resets, P)``."""
        positions = []
        for _ in range(resets):
            env.reset()
            positions.append(env.base_env.task_env._last_rand_vec.copy())
        return np.stack(positions)

    def test_seed_fixes_the_positions_and_each_reset_redraws(self):
        env = make_env("reach", from_pixels=False, seed=3)
        seeded = self._positions(env, 2)
        assert not np.array_equal(seeded[0], seeded[1])
        # set_seed(3) replays seed=3, whatever the global NumPy RNG does.
        for global_seed in (123, 456):
            np.random.seed(global_seed)
            env.set_seed(3)
            np.testing.assert_array_equal(self._positions(env, 2), seeded)
        env.set_seed(4)
        assert not np.array_equal(self._positions(env, 1)[0], seeded[0])
        env.close()


class TestValidation:
    @pytest.mark.parametrize(
        ("kwargs", "message"),
        [
            ({"image_size": 0}, "image_size must be a positive int; got 0"),
            ({"action_repeat": 2, "time_limit": 1}, r"time_limit must be an int >= action_repeat \(2\)"),
            ({"camera": "corner9"}, r"one of the model's cameras \[.*'corner2'.*\]; got 'corner9'"),
            ({"shadow_size": 0}, "shadow_size must be a positive int; got 0"),
        ],
    )
    def test_bad_arguments(self, reach_task_env, kwargs, message):
        with pytest.raises(ValueError, match=message):
            MetaWorldEnv(reach_task_env, **kwargs)

    def test_smaller_shadow_map_changes_few_pixels(self, reach_task_env):
        exact = MetaWorldEnv(reach_task_env)
        coarse = MetaWorldEnv(reach_task_env, shadow_size=1024)
        assert reach_task_env.model.vis.quality.shadowsize == 4096  # the model is left as it was
        exact.reset()
        changed = (exact.render().astype(int) != coarse.render().astype(int)).any(-1).mean()
        assert 0 < changed < 0.1
        coarse.close()
        exact.close()

    def test_close_frees_the_renderer(self, reach_task_env):
        env = MetaWorldEnv(reach_task_env, image_size=16)
        assert env.reset()["pixels"].shape == (3, 16, 16)
        env.close()
        assert env._renderer is None and env.is_closed


class TestEpisodeSuccess:
    """episode_success against a per-env Python loop written from the definition."""

    @staticmethod
    def _loop(success: torch.Tensor, done: torch.Tensor) -> list[bool]:
        result = []
        for env_success, env_done in zip(success.tolist(), done.tolist()):
            hit = False
            for step_success, step_done in zip(env_success, env_done):
                hit = hit or step_success
                if step_done:
                    break
            result.append(hit)
        return result

    def test_matches_the_loop(self):
        generator = torch.Generator().manual_seed(0)
        success = torch.rand(64, 12, generator=generator) < 0.1
        done = torch.rand(64, 12, generator=generator) < 0.15
        assert episode_success(success, done).tolist() == self._loop(success, done)

    def test_any_step_counts_and_later_episodes_do_not(self):
        success = torch.tensor([[True, False, False], [False, False, False], [False, False, True]])
        done = torch.tensor([[False, False, True], [False, False, True], [True, False, False]])
        # env 0: success at the first step only, then lost; env 2: success after its episode
        assert episode_success(success, done).tolist() == [True, False, False]
        assert first_episode_mask(done).sum(1).tolist() == [3, 3, 1]
