"""What a :class:`~torchrl_r2.training.Trainer`'s checkpoint holds, and how a resume restores it.

A checkpoint (:mod:`~torchrl_r2.training.checkpoint`) holds the learner (networks, slow critic,
return normaliser, optimiser), the train-ratio schedule, the :class:`~torchrl_r2.training.progress.RunCounters`,
the evaluation history and the training episodes' returns, the Python, numpy and torch random states, the logger's state and the
run's config as ``config.json`` holds it: tensors and plain data only. Its replay links the
rows files of the checkpoint the run wrote or resumed from last, so each checkpoint writes the
rows collected since. A resume checks every saved tensor against the rebuilt learner before
loading it, so a checkpoint of another model stops with the name of the tensor that does not fit.
"""
from __future__ import annotations

import json
import logging
from pathlib import Path

from torchrl_r2.training.checkpoint import (
    load_checkpoint,
    resolve_checkpoint,
    rng_state,
    save_checkpoint,
    set_rng_state,
)
from torchrl_r2.training.guard import NonFiniteGuard
from torchrl_r2.training.run_config import saved_config
from torchrl_r2.training.safe_load import check_tensors

__all__ = ["CheckpointedRun"]

log = logging.getLogger(__name__)


class CheckpointedRun:
    """The checkpoint side of the :class:`~torchrl_r2.training.Trainer` (its base class).

    It reads the Trainer's ``agent``, ``update_ratio``, ``counters``, ``evaluator``, ``logger``,
    ``buffer``, ``run_dir``, ``model_config`` and ``config``, and keeps ``_saved`` (the frame count
    of the newest checkpoint) and ``_checkpoint_dir`` (the checkpoint written or resumed from last).

    Examples:
        A Trainer builds envs (needs dm_control), so this is a sketch::

            trainer = Trainer(R2DreamerConfig(size="tiny"), TrainConfig(env=RunEnvSettings(task="cartpole_balance")))
            trainer._checkpoint()  # checkpoints/step_<frames>, then ``latest`` names it
    """

    _saved: int | None = None
    _checkpoint_dir: Path | None = None

    def _checkpoint(self) -> None:
        # A non-finite state never replaces the last good checkpoint.
        NonFiniteGuard.check_module(self.agent.nets, "network")
        NonFiniteGuard.check_module(self.agent.loss_module, "learner")
        self.evaluator.collect(wait=True)  # the checkpoint holds every evaluation requested before it
        frames = self.counters.frames
        state = {
            "agent": self.agent.state_dict(),
            "update_ratio": self.update_ratio.state_dict(),
            "counters": self.counters.state_dict(),
            "history": json.loads(json.dumps(self.history)),  # as eval.jsonl holds it: plain data
            "train_episodes": json.loads(json.dumps(self.evaluator.train_episodes)),
            "rng": rng_state(),
            "logger": self.logger.state_dict() if self.logger is not None else None,
            "config": self._saved_config(),
        }
        self._checkpoint_dir = save_checkpoint(
            self.run_dir, frames, state, self.buffer, keep=self.config.checkpoint.keep, previous=self._checkpoint_dir
        )
        self._saved = frames
        self.counters.schedules.checkpoint.ran(frames)

    def _saved_config(self) -> dict:
        """The two configs as ``config.json`` holds them (:func:`~torchrl_r2.training.run_config.saved_config`)."""
        return saved_config(self.model_config, self.config)

    def _resume(self, path: str) -> None:
        directory = resolve_checkpoint(path)
        state = load_checkpoint(directory, self.buffer)
        if "stream" not in state["counters"]:
            raise ValueError(
                f"resume={path!r}: this checkpoint holds transition replay from an older torchrl-r2 "
                "(before frame rows); start a new run."
            )
        check_tensors(state["agent"], self.agent.state_dict(), directory / "state.pt")
        self.agent.load_state_dict(state["agent"])
        self._checkpoint_dir = directory
        self.update_ratio.load_state_dict(state["update_ratio"])
        # The collector restarts every env: the stream closes their open episodes as truncated.
        self.counters.load_state_dict(state["counters"])
        self.evaluator.restore(state["history"], state.get("train_episodes", ()))
        set_rng_state(state["rng"])
        self._saved = self.counters.frames
        if self.logger is not None and state["logger"] is not None:
            self.logger.load_state_dict(state["logger"])
        log.info("resumed from %s at frame %d (%d updates)", path, self.counters.frames, self.counters.updates)
