"""Evaluations in their own process (eval.background): the same history as in-process ones, errors surfaced."""

from __future__ import annotations

import json
import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
import torch  # noqa: E402
import torchrl  # noqa: E402,F401  (torchrl before dm_control)

pytest.importorskip("dm_control")

from torchrl_r2 import R2DreamerConfig, make_agent  # noqa: E402
from torchrl_r2.training import Trainer  # noqa: E402
from torchrl_r2.training.checkpoint import load_checkpoint_state  # noqa: E402
from torchrl_r2.training.eval import EvalProcess  # noqa: E402


def _run(tmp_path, smoke_train_config, name: str, background: bool) -> tuple[Trainer, dict]:
    train = smoke_train_config(
        "cartpole_swingup",
        tmp_path / name,
        from_pixels=False,
        frames=240,
        time_limit=40,
        eval_every=80,
        eval_episodes=2,
        final_episodes=2,
        checkpoint_every=160,
        logger="none",
        eval_background=background,
        train_ratio=8.0,
    )
    trainer = Trainer(R2DreamerConfig(size="tiny"), train)
    if background:
        assert trainer.evaluator.background is not None
        assert trainer.evaluator.background.pid not in (None, os.getpid())
    return trainer, trainer.run()


def test_background_evaluations_match_in_process_ones(tmp_path, smoke_train_config):
    inline, inline_summary = _run(tmp_path, smoke_train_config, "inline", background=False)
    background, background_summary = _run(tmp_path, smoke_train_config, "background", background=True)
    # Every periodic evaluation kept its frame stamp and gave the same returns (weights, env seeds and
    # random state travel with the job), and training did not depend on where evaluations ran.
    assert [e["frames"] for e in background.history] == [0, 80, 160, 240]
    assert [(e["frames"], e["returns"]) for e in background.history] == [
        (e["frames"], e["returns"]) for e in inline.history
    ]
    assert background_summary["final_eval"] == inline_summary["final_eval"]
    assert len({r for e in inline.history for r in e["returns"]}) > 1  # the returns tell the policies apart
    for a, b in zip(inline.agent.nets.parameters(), background.agent.nets.parameters()):
        assert torch.equal(a, b)
    lines = [json.loads(x) for x in (tmp_path / "background" / "eval.jsonl").read_text().splitlines()]
    assert [e["frames"] for e in lines] == [0, 80, 160, 240]
    # The checkpoint at 160 waited for the evaluation requested at 160.
    state = load_checkpoint_state(tmp_path / "background" / "checkpoints" / "step_0000000160")
    assert [e["frames"] for e in state["history"]] == [0, 80, 160]
    assert background.evaluator.background is None  # closed with the run


def test_a_failing_background_evaluation_raises_in_the_training_process(tmp_path, smoke_train_config):
    train = smoke_train_config("cartpole_balance", tmp_path, from_pixels=False, time_limit=20)
    model = R2DreamerConfig(size="tiny")
    agent = make_agent(model, action_dim=1, observation_shape=(5,))
    wrong = make_agent(model, action_dim=2, observation_shape=(5,))  # weights of another shape
    worker = EvalProcess(model, train, (5,), _action_spec(), seed=0, episode_steps=10, extras={})
    try:
        worker.submit(0, wrong.nets)
        with pytest.raises(RuntimeError, match="evaluation at frame 0 failed in the evaluation process"):
            worker.poll(wait=True)
        worker.submit(5, agent.nets)
        ((frames, result),) = worker.poll(wait=True)
        assert frames == 5 and len(result["returns"]) == train.eval.episodes
    finally:
        worker.close()


def _action_spec():
    from torchrl_r2.envs import make_env

    env = make_env("cartpole_balance", from_pixels=False)
    try:
        return env.action_spec
    finally:
        env.close()
