"""The Evaluator on its own: kept and fresh env batches, the history and its files, the final evaluation."""

from __future__ import annotations

import json
import os
from functools import partial

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
import torch  # noqa: E402
import torchrl  # noqa: E402,F401  (torchrl before dm_control)

pytest.importorskip("dm_control")

from torchrl.envs import SerialEnv  # noqa: E402

from torchrl_r2 import R2DreamerConfig, make_agent  # noqa: E402
from torchrl_r2.training import EvalSettings, RunConfig, RunEnvSettings  # noqa: E402
from torchrl_r2.training.eval import EVAL_SEED_OFFSET, Evaluator  # noqa: E402
from torchrl_r2.training.progress import Every  # noqa: E402
from torchrl_r2.training.run_env import make_run_env  # noqa: E402


@pytest.fixture
def evaluator(tmp_path):
    model = R2DreamerConfig(size="tiny")
    train = RunConfig(
        env=RunEnvSettings(task="cartpole_balance", from_pixels=False, time_limit=20),
        eval=EvalSettings(episodes=1, final_episodes=2, video_every=0),
        seed=3,
    )
    torch.manual_seed(0)
    agent = make_agent(model, action_dim=1, observation_shape=(5,))
    built = []

    def make_envs(count, seed):
        env = SerialEnv(count, [partial(make_run_env, model, train, seed + i) for i in range(count)])
        built.append((count, seed, env))
        return env

    evaluator = Evaluator(agent.policy, make_envs, train, tmp_path, Every(100, 0), "cartpole_balance (r2dreamer)")
    yield evaluator, built, tmp_path
    evaluator.close()


def _lines(run_dir) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "eval.jsonl").read_text().splitlines()]


class TestEvaluator:
    def test_periodic_evaluations_share_one_env_batch_until_closed(self, evaluator):
        evaluator, built, run_dir = evaluator
        first = evaluator.evaluate(0)
        evaluator.evaluate(100)
        assert [(count, seed) for count, seed, _ in built] == [(1, 3 + EVAL_SEED_OFFSET)]
        kept = evaluator.env
        assert kept is built[0][2] and not kept.is_closed
        evaluator.close()
        assert kept.is_closed and evaluator.env is None
        assert (first["frames"], first["episodes"], len(first["returns"])) == (0, 1, 1)
        assert [e["frames"] for e in _lines(run_dir)] == [0, 100] and (run_dir / "curve.png").is_file()
        assert evaluator.schedule.next == 200  # each evaluation marks the schedule as run

    def test_the_final_evaluation_runs_once_on_fresh_envs(self, evaluator):
        evaluator, built, run_dir = evaluator
        evaluator.evaluate(40)  # a periodic one at the final frame count gives way to the final one
        final = evaluator.final(40)
        assert [(count, env.is_closed) for count, _, env in built] == [(1, False), (2, True)]
        assert final["seed"] == 3 + EVAL_SEED_OFFSET and final["episodes"] == 2
        assert [(e["frames"], e.get("final", False)) for e in _lines(run_dir)] == [(40, True)]
        assert evaluator.final(40) == final and len(built) == 2  # a finished run, resumed: not run again

    def test_restore_rewrites_eval_jsonl_from_the_history(self, evaluator):
        evaluator, _, run_dir = evaluator
        evaluator.evaluate(0)
        evaluator.evaluate(100)
        saved = [dict(e) for e in evaluator.history[:1]]
        evaluator.restore(saved)
        assert evaluator.history == saved and _lines(run_dir) == saved
