"""A whole run with discrete actions: a toy pixel suite with a OneHot (or Categorical) spec, through the Trainer.

No discrete suite ships yet, so the test registers one: a corridor whose agent moves
left, stays or moves right, rendered as a bright column. It goes through the same
path a real suite does (one ``ActionRepeatEnv`` subclass, one ``Suite`` entry).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Categorical, OneHot
from torchrl.envs import InitTracker, TransformedEnv
from torchrl.envs.utils import ExplorationType, check_env_specs, set_exploration_type

from run_configs import train_config
from torchrl_r2 import R2DreamerConfig
from torchrl_r2.envs import SUITES, ActionRepeatEnv, FrameStep, OneHotActions, Suite, make_env, register_suite
from torchrl_r2.modules import DreamerV3OneHotActor
from torchrl_r2.training import RunConfig, RunEnvSettings, Trainer
from torchrl_r2.training.replay import stored_rows
from torchrl_r2.training.run_env import make_run_env

LENGTH = 5  # corridor cells; the goal is the last one


class Corridor(ActionRepeatEnv):
    """Cells ``0 .. LENGTH - 1``; actions left / stay / right; reward 1 and a terminal state at the goal."""

    def __init__(self, *, index_actions: bool = False, seed: int = 0, **settings):
        super().__init__(**settings)
        self.index_actions = index_actions
        spec = Categorical(3, dtype=torch.int64) if index_actions else OneHot(3)
        self._make_specs(spec, state_dim=1)
        self._rng = np.random.default_rng(seed)
        self.position = 0

    def seed_env(self, seed: int | None) -> None:
        self._rng = np.random.default_rng(seed)

    def _reset_frame(self) -> None:
        self.position = int(self._rng.integers(0, LENGTH - 1))

    def _prepare_action(self, action: np.ndarray) -> int:
        # (3,) one-hot, or the index itself
        return int(action) if self.index_actions else int(action.argmax(-1))

    def _frame_step(self, action: int) -> FrameStep:
        self.position = min(max(self.position + action - 1, 0), LENGTH - 1)
        at_goal = self.position == LENGTH - 1
        return FrameStep(float(at_goal), terminated=at_goal)

    def _observe(self) -> torch.Tensor:
        if not self.from_pixels:
            return torch.tensor([self.position / (LENGTH - 1)])
        size = self.image_size
        frame = torch.zeros(3, size, size, dtype=torch.uint8)
        column = self.position * size // LENGTH
        frame[0, :, column : column + size // LENGTH] = 255
        return frame


def make_corridor(task, settings):
    env = Corridor(
        index_actions=task == "corridor_index",
        seed=settings.seed,
        from_pixels=settings.from_pixels,
        image_size=settings.image_size,
        action_repeat=settings.action_repeat,
        time_limit=settings.time_limit,
        device=settings.device,
    )
    return TransformedEnv(env, InitTracker())


@pytest.fixture(scope="module", autouse=True)
def corridor_suite():
    suite = register_suite(
        Suite(
            name="corridor",
            title="Corridor",
            build=make_corridor,
            time_limit=24,
            action_repeat=1,
            tasks=("corridor", "corridor_index"),
            observation_keys=("pixels", "observation"),
        )
    )
    yield suite
    SUITES.unregister("corridor")


class TestToySuite:
    def test_defaults_come_from_the_table(self):
        train = RunConfig(env=RunEnvSettings(task="corridor"))
        assert train.env.time_limit == 24 and train.env.action_repeat == 1
        env = make_env("corridor", image_size=16)
        assert env.base_env.max_agent_steps == 24 and env.base_env.action_repeat == 1
        check_env_specs(env)

    def test_index_actions_become_one_hot(self):
        env = make_env("corridor_index", from_pixels=False, seed=1)
        assert isinstance(env.transform[-1], OneHotActions)
        assert isinstance(env.action_spec, OneHot) and env.action_spec.shape == (3,)
        check_env_specs(env)
        td = env.reset()
        start = env.base_env.position
        td["action"] = torch.tensor([0.0, 0.0, 1.0])  # right
        out = env.step(td)
        assert env.base_env.position == start + 1
        assert torch.equal(out["action"], torch.tensor([0.0, 0.0, 1.0]))  # the caller keeps the one-hot

    def test_primer_and_policy_act_with_one_hots(self):
        model = R2DreamerConfig(size="tiny")
        env = make_run_env(model, RunConfig(env=RunEnvSettings(task="corridor_index", image_size=16)), seed=0)
        assert env.reset()["previous_action"].shape == (3,)


def _configs(run_dir, **train):
    model = R2DreamerConfig(size="tiny", imagination_horizon=3, warmup_updates=0, lr=1e-3)
    fields = dict(
        task="corridor",
        image_size=16,
        frames=120,
        num_envs=2,
        steps_per_collect=10,
        batch_size=2,
        batch_length=8,
        train_ratio=16,
        replay_capacity=1000,
        eval_every=60,
        eval_episodes=1,
        final_episodes=2,
        random_baseline=True,
        random_episodes=3,
        video_every=1,
        log_every=60,
        checkpoint_every=10**9,
        run_dir=str(run_dir),
        threads=1,
        progress=False,
    )
    fields.update(train)
    return model, train_config(**fields)


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("corridor")
    trainer = Trainer(*_configs(run_dir))
    summary = trainer.run()
    return run_dir, trainer, summary


class TestDiscreteRun:
    def test_the_agent_has_the_one_hot_actor(self, finished_run):
        _, trainer, _ = finished_run
        assert isinstance(trainer.agent.nets.actor, DreamerV3OneHotActor)
        assert trainer.agent.nets.action_space.sizes == (3,)
        assert isinstance(trainer.agent.imagination_env.action_spec, OneHot)

    def test_run_collects_updates_and_evaluates(self, finished_run):
        run_dir, trainer, summary = finished_run
        assert summary["frames"] >= 120 and summary["updates"] > 0 and summary["episodes"] > 0
        assert len(summary["final_eval"]["returns"]) == 2
        # The random baseline: uniform over the three actions, on the state vector.
        assert len(summary["random_baseline"]["returns"]) == 3
        evals = [json.loads(line) for line in (run_dir / "eval.jsonl").read_text().splitlines()]
        assert evals[0]["frames"] == 0 and evals[-1]["final"]
        assert list((run_dir / "videos").glob("*.gif"))
        assert all(torch.isfinite(p).all() for p in trainer.agent.nets.parameters())

    def test_frame_rows_hold_one_hot_actions_and_zeros_on_last_frames(self, finished_run):
        _, trainer, _ = finished_run
        rows = stored_rows(trainer.buffer)
        action, done = rows.get("action"), rows.get("done").squeeze(-1)
        assert action.dtype == torch.float32 and action.shape[-1] == 3
        assert done.any() and (action[done] == 0).all()
        assert (action[~done].sum(-1) == 1).all() and ((action[~done] == 0) | (action[~done] == 1)).all()

    def test_policy_mode_is_a_one_hot(self, finished_run):
        _, trainer, _ = finished_run
        nets = trainer.agent.nets
        td = TensorDict(
            {
                "pixels": torch.randint(0, 255, (4, 3, 16, 16), dtype=torch.uint8),
                "state": torch.zeros(4, nets.state_dim),
                "belief": torch.zeros(4, nets.belief_dim),
                "previous_action": torch.zeros(4, 3),
                "is_init": torch.ones(4, 1, dtype=torch.bool),
            },
            [4],
        )
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            out = trainer.agent.policy(td)
        logits = out["logits"]
        assert torch.equal(out["action"], torch.nn.functional.one_hot(logits.argmax(-1), 3).float())
        assert torch.equal(out["next", "previous_action"], out["action"])
