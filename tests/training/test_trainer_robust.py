"""The Trainer survives env failures and non-finite batches, and stops cleanly on persistent ones."""

from __future__ import annotations

import os

import pytest
import torch

os.environ.setdefault("MUJOCO_GL", "egl")
import torchrl  # noqa: E402,F401  (torchrl before dm_control)

pytest.importorskip("dm_control")

from dm_control.rl.control import PhysicsError  # noqa: E402

from run_configs import state_loop_config  # noqa: E402
from torchrl_r2 import R2DreamerConfig  # noqa: E402
from torchrl_r2.envs.dmc import DMCEnv  # noqa: E402
from torchrl_r2.training import Trainer  # noqa: E402
from torchrl_r2.training import trainer as trainer_module  # noqa: E402
from torchrl_r2.training.checkpoint import load_checkpoint, resolve_checkpoint  # noqa: E402
from torchrl_r2.training.guard import NonFiniteUpdateError  # noqa: E402
from torchrl_r2.training.replay import make_replay_buffer, stored_rows  # noqa: E402

FAULT_STEP = 7  # agent step of every episode at which the physics "explodes"


def _configs(run_dir, **train):
    model = R2DreamerConfig(size="tiny", imagination_horizon=2, warmup_updates=0, lr=1e-3)
    fields = dict(time_limit=60, frames=120, log_every=20, checkpoint_every=40)
    fields.update(train)
    return model, state_loop_config(run_dir, **fields)


def _nan_batches(monkeypatch, bad) -> list[int]:
    """Sample as usual, but give batch number ``i`` a NaN reward when ``bad(i)``; return the call log."""
    calls = []
    sample = trainer_module.sample_rows

    def sampling(*args, **kwargs):
        rows, index = sample(*args, **kwargs)
        calls.append(len(calls))
        if bad(calls[-1]):
            rows["reward"][0, 2] = float("nan")  # the reward of the learner batch's step 1
        return rows, index

    monkeypatch.setattr(trainer_module, "sample_rows", sampling)
    return calls


@pytest.fixture(scope="module")
def faulty_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("faulty")
    monkeypatch = pytest.MonkeyPatch()
    step = DMCEnv._step

    def unstable_step(self, tensordict):
        if self._agent_steps == FAULT_STEP - 1:
            raise PhysicsError("Physics state is invalid. Warning(s) raised: mjWARN_BADQACC")
        return step(self, tensordict)

    monkeypatch.setattr(DMCEnv, "_step", unstable_step)
    calls = _nan_batches(monkeypatch, lambda i: i in (1, 2))
    try:
        trainer = Trainer(*_configs(run_dir))
        summary = trainer.run()
    finally:
        monkeypatch.undo()
    return run_dir, trainer, summary, len(calls)


class TestTrainerRobustness:
    def test_env_failures_end_episodes_and_training_goes_on(self, faulty_run):
        run_dir, trainer, summary, _ = faulty_run
        assert summary["frames"] >= 120 and summary["updates"] > 0
        # Every episode ended at the failure: FAULT_STEP transitions, so FAULT_STEP + 1 frames in replay
        # (the first, then one per step), the last one truncated with reward 0.
        stored = stored_rows(trainer.buffer)
        truncated = stored.get("truncated").squeeze(-1)
        reward = stored.get("reward").squeeze(-1)
        assert trainer.env_faults == int(truncated.sum()) == trainer.counters.episodes
        assert (reward[truncated] == 0).all() and not stored.get("terminated").any()
        assert torch.equal(truncated, stored.get("done").squeeze(-1))
        episode = stored.get("episode")
        ended = episode[truncated]
        lengths = torch.stack([(episode == e).sum() for e in ended])
        assert (lengths == FAULT_STEP + 1).all()

    def test_non_finite_batches_are_skipped(self, faulty_run):
        _, trainer, summary, calls = faulty_run
        assert trainer.guard.skipped == 2 and summary["updates"] == calls - 2
        assert all(torch.isfinite(p).all() for p in trainer.agent.nets.parameters())

    def test_counts_are_logged_and_checkpointed(self, faulty_run):
        run_dir, trainer, _, _ = faulty_run
        scalars = run_dir / "logs" / "scalars"
        last = {
            name: (scalars / f"{name}.csv").read_text().strip().splitlines()[-1]
            for name in ("env_faults", "skipped_updates")
        }
        assert float(last["skipped_updates"].split(",")[-1]) == 2
        assert float(last["env_faults"].split(",")[-1]) > 0
        state = load_checkpoint(run_dir, make_replay_buffer(1000, 5))
        assert state["counters"]["env_faults"] == trainer.env_faults
        assert state["counters"]["guard"] == {"skipped": 2, "consecutive": 0}

    def test_persistent_nans_stop_the_run_and_keep_the_checkpoint(self, tmp_path, monkeypatch):
        run_dir = tmp_path / "run"
        trainer = Trainer(*_configs(run_dir, max_nonfinite_skips=3, frames=400))
        latest = run_dir / "checkpoints" / "latest"
        _nan_batches(monkeypatch, lambda i: latest.exists())
        with pytest.raises(NonFiniteUpdateError, match=r"3 consecutive learner updates .*\(resume with resume="):
            trainer.run()
        assert trainer.guard.consecutive == 3
        state = load_checkpoint(run_dir, make_replay_buffer(1000, 5))
        assert state["counters"]["frames"] <= trainer.frames < 400
        assert not (run_dir / "summary.json").exists()
        # Nor is a non-finite state ever written over it.
        kept = resolve_checkpoint(run_dir)
        with torch.no_grad():
            trainer.agent.nets.reward.model[0].weight[0, 0] = float("inf")
        with pytest.raises(NonFiniteUpdateError, match=r"network state is not finite \(reward\.model\.0\.weight"):
            trainer.run_state.save()
        assert resolve_checkpoint(run_dir) == kept
