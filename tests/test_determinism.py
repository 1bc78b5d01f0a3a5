"""The same seed gives the same losses: learner updates, a checkpoint round trip, and a whole Trainer run (CPU)."""

from __future__ import annotations

import copy
import os

import pytest
import torch

from torchrl_r2 import R2DreamerConfig, make_agent, make_sample
from torchrl_r2.training.checkpoint import rng_state, set_rng_state
from torchrl_r2.training.guard import NonFiniteGuard

A = 2
UPDATES = 4


def _config() -> R2DreamerConfig:
    return R2DreamerConfig(size="tiny", imagination_horizon=3, warmup_updates=0, lr=1e-3)


def _batches(seed: int) -> list:
    generator = torch.Generator().manual_seed(seed)
    return [make_sample(_config(), A, batch=2, length=4, generator=generator) for _ in range(UPDATES)]


def _losses(metrics) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in metrics.items() if k.startswith("loss_")}


def _run(seed: int, guard: bool = False) -> list[dict]:
    torch.manual_seed(seed)
    agent = make_agent(_config(), A, guard=NonFiniteGuard() if guard else None)
    return [_losses(agent.update(batch)) for batch in _batches(seed)]


def _assert_identical(first: list[dict], second: list[dict]) -> None:
    for step, (a, b) in enumerate(zip(first, second, strict=True)):
        assert a.keys() == b.keys()
        different = [k for k in a if not torch.equal(a[k], b[k])]
        assert not different, f"update {step}: {different}"


class TestDeterminism:
    @pytest.mark.parametrize("guard", [False, True])
    def test_same_seed_same_losses(self, guard):
        first, second = _run(0, guard), _run(0, guard)
        _assert_identical(first, second)
        # Not vacuous: another seed gives other losses.
        other = _run(1, guard)
        assert not torch.equal(first[-1]["loss_model_barlow"], other[-1]["loss_model_barlow"])

    def test_checkpoint_round_trip_continues_identically(self):
        torch.manual_seed(0)
        agent = make_agent(_config(), A)
        batches = _batches(0)
        straight, saved = [], None
        for step, batch in enumerate(batches):
            if step == 2:
                # A deep copy, as torch.save makes: state_dict() shares the live tensors.
                saved = copy.deepcopy((agent.state_dict(), rng_state()))
            straight.append(_losses(agent.update(batch)))
        torch.manual_seed(123)  # a different fresh initialisation, overwritten by the checkpoint
        resumed = make_agent(_config(), A)
        resumed.load_state_dict(saved[0])
        set_rng_state(saved[1])
        _assert_identical(straight[2:], [_losses(resumed.update(batch)) for batch in batches[2:]])


@pytest.mark.slow
def test_trainer_runs_with_the_same_seed_match(tmp_path, monkeypatch):
    os.environ.setdefault("MUJOCO_GL", "egl")
    import torchrl  # noqa: F401  (torchrl before dm_control)

    pytest.importorskip("dm_control")
    from torchrl_r2.training import (
        CheckpointSettings,
        EvalSettings,
        LoggerSettings,
        RunConfig,
        RunEnvSettings,
        Trainer,
        TrainSettings,
    )

    def losses(run_dir, seed) -> list[dict]:
        model = _config()
        train = RunConfig(
            env=RunEnvSettings(task="cartpole_balance", from_pixels=False, time_limit=60, num_envs=2),
            train=TrainSettings(
                steps=80, steps_per_collect=5, batch_size=2, batch_length=4, train_ratio=8, replay_capacity=1000
            ),
            eval=EvalSettings(every=10**9, episodes=1, video_every=0),
            logger=LoggerSettings(log_every=10**9, backend="none"),
            checkpoint=CheckpointSettings(every=10**9),
            run_dir=str(run_dir),
            threads=1,
            progress=False,
            seed=seed,
        )
        trainer = Trainer(model, train)
        recorded, update = [], trainer.agent.update
        trainer.agent.update = lambda batch: recorded.append(_losses(update(batch))) or recorded[-1]
        trainer.run()
        return recorded

    first, second = losses(tmp_path / "a", 0), losses(tmp_path / "b", 0)
    assert len(first) >= 5
    _assert_identical(first, second)
    other = losses(tmp_path / "c", 1)
    assert not torch.equal(first[-1]["loss_model_reward"], other[-1]["loss_model_reward"])
