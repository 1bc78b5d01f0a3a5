"""Tests for torchrl_r2.envs.make_env, DMC_TASKS and add_state_primer."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402
import torchrl  # noqa: E402,F401  (torchrl before dm_control: the other order segfaults)
from tensordict.nn import TensorDictModule  # noqa: E402
from torchrl.collectors import Collector  # noqa: E402
from torchrl.envs.utils import check_env_specs, step_mdp  # noqa: E402

pytest.importorskip("dm_control")

import dm_env  # noqa: E402
from dm_control import suite  # noqa: E402

import torchrl_r2.envs.requirements as requirements_module  # noqa: E402
from torchrl_r2.envs import DMC_TASKS, add_state_primer, make_env  # noqa: E402
from torchrl_r2.envs.dmc import DMCEnv, split_dmc_task  # noqa: E402


class _TerminatingEnv:
    """dm_env stand-in: reward 1 per control step, ends with discount 0 after `length` steps."""

    def __init__(self, length: int):
        self.length = length
        self.count = 0

    def action_spec(self):
        return dm_env.specs.BoundedArray((2,), np.float64, -1.0, 1.0)

    def observation_spec(self):
        return {"count": dm_env.specs.Array((), np.float64)}

    def reset(self):
        self.count = 0
        return dm_env.restart({"count": 0.0})

    def step(self, action):
        self.count += 1
        observation = {"count": float(self.count)}
        if self.count >= self.length:
            return dm_env.termination(1.0, observation)
        return dm_env.transition(1.0, observation)


def _raw_observation(timestep) -> np.ndarray:
    return np.concatenate([np.asarray(v, dtype=np.float32).ravel() for v in timestep.observation.values()])


def _count_renders(monkeypatch, env) -> list:
    """Wraps the env's physics.render so every call is recorded."""
    physics = env.base_env.physics
    calls = []
    render = physics.render

    def counting_render(*args, **kwargs):
        calls.append((args, kwargs))
        return render(*args, **kwargs)

    monkeypatch.setattr(physics, "render", counting_render)
    return calls


class TestMakeDmcEnv:
    def test_pixel_specs_and_output(self):
        env = make_env("walker_walk", image_size=32)
        td = env.rand_step(env.reset())
        assert td["pixels"].dtype == torch.uint8
        assert td["pixels"].shape == (3, 32, 32)
        assert td["is_init"].item() and not td["next", "is_init"].item()
        assert td["next", "reward"].dtype == torch.float32
        assert td["next", "reward"].shape == (1,)
        for key in ("done", "terminated", "truncated"):
            assert td["next", key].dtype == torch.bool and td["next", key].shape == (1,)
        assert "observation" not in td.keys()
        spec = env.action_spec
        assert spec.dtype == torch.float32 and spec.shape == (6,)
        assert (spec.space.low == -1).all() and (spec.space.high == 1).all()

    def test_proprio_specs_and_no_render(self, monkeypatch):
        env = make_env("walker_walk", from_pixels=False)
        calls = _count_renders(monkeypatch, env)
        td = env.rollout(5)
        assert td["observation"].dtype == torch.float32
        # walker: orientations 14 + height 1 + velocity 9
        assert td["observation"].shape == (5, 24)
        assert "pixels" not in td.keys()
        assert calls == []

    @pytest.mark.parametrize("from_pixels", [True, False])
    def test_check_env_specs(self, from_pixels):
        check_env_specs(make_env("cartpole_balance", from_pixels=from_pixels, image_size=16))

    @pytest.mark.parametrize("task", ["walker_walk", "quadruped_walk"])
    def test_reward_and_observation_match_raw_dm_control(self, task):
        # quadruped's action bounds are not [-1, 1], so this also checks the action map
        env = make_env(task, from_pixels=False, seed=3)
        domain, name = task.split("_")
        raw = suite.load(domain, name, task_kwargs={"random": 3})
        bounds = raw.action_spec()
        generator = torch.Generator().manual_seed(0)
        td = env.reset()
        timestep = raw.reset()
        torch.testing.assert_close(td["observation"], torch.from_numpy(_raw_observation(timestep)))
        for _ in range(6):
            action = torch.rand(env.action_spec.shape, generator=generator) * 2 - 1
            td = env.step(td.set("action", action))
            raw_action = bounds.minimum + (action.double().numpy() + 1) / 2 * (bounds.maximum - bounds.minimum)
            raw_reward = 0.0
            for _ in range(2):
                timestep = raw.step(raw_action)
                raw_reward += timestep.reward
            assert td["next", "reward"].item() == np.float32(raw_reward)
            torch.testing.assert_close(td["next", "observation"], torch.from_numpy(_raw_observation(timestep)))
            td = step_mdp(td)

    def test_one_render_per_agent_step(self, monkeypatch):
        env = make_env("walker_walk", image_size=24, action_repeat=4)
        calls = _count_renders(monkeypatch, env)
        td = env.reset()
        assert len(calls) == 1
        env.rollout(5, auto_reset=False, tensordict=td)
        assert len(calls) == 6
        assert calls[0] == ((24, 24), {"camera_id": 0})

    def test_truncates_after_time_limit(self):
        env = make_env("walker_walk", from_pixels=False, time_limit=20)
        td = env.rollout(50, break_when_any_done=True)
        assert td.shape == (10,)
        truncated = td["next", "truncated"].squeeze(-1)
        assert truncated[-1] and not truncated[:-1].any()
        assert not td["next", "terminated"].any()
        torch.testing.assert_close(td["next", "done"], td["next", "truncated"])

    def test_termination_stops_the_repeat(self):
        env = DMCEnv(_TerminatingEnv(length=6), from_pixels=False, action_repeat=4)
        td = env.rollout(5, break_when_any_done=True)
        assert td.shape == (2,)
        # second agent step: 2 of its 4 control steps run before the episode ends
        assert td["next", "reward"].squeeze(-1).tolist() == [4.0, 2.0]
        assert td["next", "observation"].squeeze(-1).tolist() == [4.0, 6.0]
        assert td["next", "terminated"][-1].item() and not td["next", "truncated"].any()

    def test_default_limit_is_500_agent_steps(self):
        env = make_env("cartpole_balance", from_pixels=False)
        td = env.rollout(600, break_when_any_done=True)
        assert td.shape == (500,)
        assert td["next", "truncated"][-1].item()

    def test_seeding(self):
        def first_frame(seed):
            return make_env("walker_walk", image_size=32, seed=seed).reset()["pixels"]

        torch.testing.assert_close(first_frame(0), first_frame(0), rtol=0, atol=0)
        assert not torch.equal(first_frame(0), first_frame(1))
        env = make_env("walker_walk", from_pixels=False, seed=5)
        env.set_seed(7)
        expected = make_env("walker_walk", from_pixels=False, seed=7).reset()["observation"]
        torch.testing.assert_close(env.reset()["observation"], expected)

    def test_quadruped_camera(self):
        env = make_env("quadruped_walk", image_size=32, seed=1)
        raw = suite.load("quadruped", "walk", task_kwargs={"random": 1})
        raw.reset()
        expected = torch.from_numpy(raw.physics.render(32, 32, camera_id=2).copy()).permute(2, 0, 1)
        assert env.base_env.camera_id == 2
        torch.testing.assert_close(env.reset()["pixels"], expected, rtol=0, atol=0)
        assert make_env("quadruped_walk", camera_id=0).base_env.camera_id == 0
        assert make_env("fish_swim", image_size=16).base_env.camera_id == 3

    def test_shadow_size_replaces_the_shadow_map_and_moves_few_pixels(self):
        exact = make_env("cartpole_swingup", seed=0)
        coarse = make_env("cartpole_swingup", seed=0, shadow_size=512)
        assert exact.base_env.physics.model.vis.quality.shadowsize == 2048  # dm_control's own
        assert coarse.base_env.physics.model.vis.quality.shadowsize == 512
        actions = torch.linspace(-1.0, 1.0, 30).sin().unsqueeze(-1)
        frames = []
        for env in (exact, coarse):
            td = env.reset()
            shown = [td["pixels"]]
            for action in actions:
                td = step_mdp(env.step(td.set("action", action)))
                shown.append(td["pixels"])
            frames.append(torch.stack(shown).int())
        changed = (frames[0] - frames[1]).abs().amax(1) > 0  # (steps, H, W) pixels
        # the same scene: a shadow edge moves on a few pixels of some frames (measured 0.4 per frame)
        assert 0 < changed.sum() < 0.01 * changed.numel()
        # an explicit 2048 is dm_control's own map: the same first frame, bit for bit
        torch.testing.assert_close(
            make_env("cartpole_swingup", seed=0, shadow_size=2048).reset()["pixels"],
            frames[0][0].to(torch.uint8),
            rtol=0,
            atol=0,
        )

    @pytest.mark.parametrize("shadow_size, error", [(0, ValueError), (256.0, TypeError), (True, TypeError)])
    def test_bad_shadow_size(self, shadow_size, error):
        with pytest.raises(error, match="shadow_size"):
            make_env("cartpole_balance", shadow_size=shadow_size)

    def test_paper_tasks(self):
        assert isinstance(DMC_TASKS, tuple)
        assert len(DMC_TASKS) == len(set(DMC_TASKS)) == 20
        for task in DMC_TASKS:
            # the rule of the authors' envs/dmc.py
            tokens = task.split("_")
            cut = -2 if "sparse" in task or "finger_turn" in task else -1
            assert split_dmc_task(task) == ("_".join(tokens[:cut]), "_".join(tokens[cut:]))
        for task in ("cartpole_balance_sparse", "finger_turn_easy", "ball_in_cup_catch"):
            assert task in DMC_TASKS
            assert make_env(task, from_pixels=False).base_env.action_spec.shape[0] >= 1
        assert make_env("point_mass_easy", from_pixels=False).action_spec.shape == (2,)

    def test_unknown_task(self):
        with pytest.raises(ValueError, match="walker_wlak") as info:
            make_env("walker_wlak")
        assert all(task in str(info.value) for task in DMC_TASKS)

    @pytest.mark.parametrize("kwargs", [{"action_repeat": 0}, {"image_size": -1}, {"time_limit": 1}])
    def test_bad_arguments(self, kwargs):
        name = next(iter(kwargs))
        with pytest.raises(ValueError, match=name):
            make_env("cartpole_balance", **kwargs)

    def test_missing_dm_control(self, monkeypatch):
        monkeypatch.setattr(requirements_module.importlib.util, "find_spec", lambda name: None)
        with pytest.raises(ImportError, match=r"torchrl-r2\[dmc\]"):
            make_env("walker_walk")


class TestAddStatePrimer:
    def test_reset_zeros_and_carry(self):
        env = add_state_primer(make_env("cartpole_balance", from_pixels=False), 6, 4, 1)
        td = env.reset()
        for key, size in (("state", 6), ("belief", 4), ("previous_action", 1)):
            assert td[key].dtype == torch.float32
            torch.testing.assert_close(td[key], torch.zeros(size))
        td["belief"] = torch.ones(4)
        td = env.rand_step(td)
        torch.testing.assert_close(td["next", "belief"], torch.ones(4))
        check_env_specs(env)

    @pytest.mark.parametrize("bad", [{"state_dim": 0}, {"belief_dim": 2.0}, {"action_dim": True}])
    def test_bad_dims(self, bad):
        dims = {"state_dim": 2, "belief_dim": 2, "action_dim": 1, **bad}
        with pytest.raises(ValueError, match=next(iter(bad))):
            add_state_primer(make_env("cartpole_balance", from_pixels=False), **dims)

    def test_recurrent_random_policy_in_collector(self):
        env = add_state_primer(make_env("walker_walk", image_size=16, time_limit=40), 8, 4, 6)

        def act(pixels, state, belief, previous_action):
            # (A,) uniform in [-1, 1]; reading the primed keys checks they reach the policy
            return torch.rand_like(previous_action) * 2 - 1 + 0 * (state.sum() + belief.sum())

        policy = TensorDictModule(act, in_keys=["pixels", "state", "belief", "previous_action"], out_keys=["action"])
        collector = Collector(env, policy, frames_per_batch=25, total_frames=50)
        batches = list(collector)
        collector.shutdown()
        assert len(batches) == 2
        batch = batches[-1]
        assert batch.shape == (25,)
        assert batch["pixels"].shape == (25, 3, 16, 16)
        assert batch["belief"].shape == (25, 4)
        # 20 agent steps per episode: frames 0 and 20 of the first batch start episodes
        assert batches[0]["is_init"].squeeze(-1).nonzero().squeeze(-1).tolist() == [0, 20]
