"""What a :class:`~torchrl_r2.training.Trainer`'s checkpoint holds, and how a resume restores it.

:class:`RunState` holds the parts of a run that a checkpoint saves, given explicitly: the
learner (networks, slow critic, return normaliser, optimiser), the train-ratio schedule, the
:class:`~torchrl_r2.training.progress.RunCounters`, the evaluator (evaluation history and the
training episodes' returns), the logger's state, the replay buffer and the run's config as
``config.json`` holds it; with them, the Python, numpy and torch random states. Tensors and
plain data only. :mod:`~torchrl_r2.training.checkpoint` writes and reads the directories. A
checkpoint's replay links the rows files of the checkpoint the run wrote or resumed from last,
so each checkpoint writes the rows collected since. A resume checks every saved tensor against
the rebuilt learner before loading it, so a checkpoint of another model stops with the name of
the tensor that does not fit.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

from torchrl.data import TensorDictReplayBuffer
from torchrl.trainers.algorithms import DreamerV3UpdateRatio

from torchrl_r2.agent import R2DreamerAgent
from torchrl_r2.training.checkpoint import (
    load_checkpoint,
    resolve_checkpoint,
    rng_state,
    save_checkpoint,
    set_rng_state,
)
from torchrl_r2.training.eval import Evaluator
from torchrl_r2.training.guard import NonFiniteGuard
from torchrl_r2.training.progress import RunCounters
from torchrl_r2.training.safe_load import check_tensors

__all__ = ["RunState"]

log = logging.getLogger(__name__)


class RunState:
    """The parts of a run that its checkpoints save and a resume restores.

    Args:
        agent (R2DreamerAgent): The learner.
        update_ratio (DreamerV3UpdateRatio): The train-ratio schedule.
        counters (RunCounters): Where the run stands.
        evaluator (Evaluator): The evaluations and the training episodes' returns.
        logger: The TorchRL logger, or ``None``.
        buffer (TensorDictReplayBuffer): The replay buffer.
        run_dir (Path): The run directory (checkpoints go to ``run_dir / "checkpoints"``).
        config (dict): The run's configs as ``config.json`` holds them.
        keep (int): Checkpoints kept on disk.

    Attributes:
        saved_frames (int or None): The frame count the newest checkpoint holds (the end of
            a run saves only what is new).
        directory (Path or None): The checkpoint written or resumed from last (the next one
            links its replay rows).

    Examples:
        A Trainer builds envs (needs dm_control), so this is a sketch::

            trainer = Trainer(R2DreamerConfig(size="tiny"), RunConfig(env=RunEnvSettings(task="cartpole_balance")))
            trainer.run_state.save()  # checkpoints/step_<frames>, then ``latest`` names it
    """

    def __init__(
        self,
        agent: R2DreamerAgent,
        update_ratio: DreamerV3UpdateRatio,
        counters: RunCounters,
        evaluator: Evaluator,
        logger,
        buffer: TensorDictReplayBuffer,
        run_dir: Path,
        config: dict,
        keep: int,
    ):
        self.agent, self.update_ratio, self.counters, self.evaluator = agent, update_ratio, counters, evaluator
        self.logger, self.buffer, self.run_dir, self.config, self.keep = logger, buffer, run_dir, config, keep
        self.saved_frames: int | None = None
        self.directory: Path | None = None

    def save(self) -> None:
        """Write a checkpoint of the run as it stands; a non-finite learner never replaces the last good one."""
        NonFiniteGuard.check_module(self.agent.nets, "network")
        NonFiniteGuard.check_module(self.agent.loss_module, "learner")
        self.evaluator.collect(wait=True)  # the checkpoint holds every evaluation requested before it
        frames = self.counters.frames
        state = {
            "agent": self.agent.state_dict(),
            "update_ratio": self.update_ratio.state_dict(),
            "counters": self.counters.state_dict(),
            "history": json.loads(json.dumps(self.evaluator.history)),  # as eval.jsonl holds it: plain data
            "train_episodes": json.loads(json.dumps(self.evaluator.train_episodes)),
            "rng": rng_state(),
            "logger": self.logger.state_dict() if self.logger is not None else None,
            "config": self.config,
        }
        self.directory = save_checkpoint(
            self.run_dir, frames, state, self.buffer, keep=self.keep, previous=self.directory
        )
        self.saved_frames = frames
        self.counters.schedules.checkpoint.ran(frames)

    def restore(self, path: str) -> None:
        """Load the checkpoint that ``path`` names (a run directory or a checkpoint directory)."""
        directory = resolve_checkpoint(path)
        state = load_checkpoint(directory, self.buffer)
        if "stream" not in state["counters"]:
            raise ValueError(
                f"resume={path!r}: this checkpoint holds transition replay from an older torchrl-r2 "
                "(before frame rows); start a new run."
            )
        check_tensors(state["agent"], self.agent.state_dict(), directory / "state.pt")
        self.agent.load_state_dict(state["agent"])
        self.directory = directory
        self.update_ratio.load_state_dict(state["update_ratio"])
        # The collector restarts every env: the stream closes their open episodes as truncated.
        self.counters.load_state_dict(state["counters"])
        self.evaluator.restore(state["history"], state.get("train_episodes", ()))
        set_rng_state(state["rng"])
        self.saved_frames = self.counters.frames
        if self.logger is not None and state["logger"] is not None:
            self.logger.load_state_dict(state["logger"])
        log.info("resumed from %s at frame %d (%d updates)", path, self.counters.frames, self.counters.updates)
