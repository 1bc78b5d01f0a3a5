"""The loop's public callbacks: each collect, update and evaluation, in order, with the right counters."""

from __future__ import annotations

import os

import pytest
import torch

os.environ.setdefault("MUJOCO_GL", "egl")
import torchrl  # noqa: E402,F401  (torchrl before dm_control)

pytest.importorskip("dm_control")

from run_configs import state_loop_config  # noqa: E402
from torchrl_r2 import R2DreamerConfig  # noqa: E402
from torchrl_r2.training import Trainer  # noqa: E402
from torchrl_r2.training.callbacks import EVENTS, LoopCallbacks, LoopEvent  # noqa: E402


def _trainer(run_dir) -> Trainer:
    model = R2DreamerConfig(size="tiny", imagination_horizon=2, warmup_updates=0)
    train = state_loop_config(run_dir, frames=80, eval_every=40, final_episodes=1, log_every=40, logger="none")
    return Trainer(model, train)


@pytest.fixture(scope="module")
def observed(tmp_path_factory):
    trainer = _trainer(tmp_path_factory.mktemp("callbacks"))
    seen: list[LoopEvent] = []
    for event in EVENTS:
        trainer.add_callback(event, seen.append)
    summary = trainer.run()
    return trainer, summary, seen


class TestLoopCallbacks:
    def test_every_collect_is_seen_with_its_batch_and_counters(self, observed):
        trainer, summary, seen = observed
        collects = [info for info in seen if info.event == "collect"]
        # 2 envs x 5 steps x action repeat per batch
        per_batch = 2 * 5 * trainer.config.env.action_repeat
        assert [info.frames for info in collects] == list(range(per_batch, summary["frames"] + 1, per_batch))
        assert all(info.batch.batch_size == torch.Size([2, 5]) for info in collects)
        assert all(info.metrics is None and info.record is None for info in collects)

    def test_every_update_is_seen_once_in_order(self, observed):
        trainer, summary, seen = observed
        updates = [info for info in seen if info.event == "update"]
        assert [info.updates for info in updates] == list(range(1, summary["updates"] + 1))
        assert summary["updates"] > 0
        assert all("loss_model_barlow" in info.metrics.keys() for info in updates)
        assert all(info.batch.batch_size[0] == trainer.config.train.batch_size for info in updates)

    def test_the_events_come_in_loop_order(self, observed):
        _, _, seen = observed
        # An update follows the collect of the batch it trained after; its frame count is that collect's.
        frames = 0
        for info in seen:
            if info.event == "collect":
                assert info.frames > frames
                frames = info.frames
            elif info.event == "update":
                assert info.frames == frames

    def test_every_evaluation_is_seen_with_its_record(self, observed):
        trainer, _, seen = observed
        evaluations = [info for info in seen if info.event == "evaluate"]
        assert [info.record for info in evaluations] == trainer.history
        assert [info.record["frames"] for info in evaluations] == [0, 40, 80]
        assert evaluations[-1].record.get("final") is True
        # Each comes after the collect that reached its frame count.
        for info in evaluations:
            assert info.frames == info.record["frames"]

    def test_an_unknown_event_is_refused(self, tmp_path):
        with pytest.raises(ValueError, match="unknown loop event 'after_update'"):
            LoopCallbacks().add("after_update", print)
