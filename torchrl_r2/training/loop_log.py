"""The training loop's periodic log: rates since the previous log line, counters, training returns, metrics."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDictBase

from torchrl_r2.training.progress import RunCounters

__all__ = ["LogMark", "finished_returns", "loop_scalars"]


@dataclass(frozen=True)
class LogMark:
    """Where the loop stood at its previous log line; the rates of the next one are measured from it.

    Args:
        time (float): ``time.perf_counter()`` seconds.
        frames (int): Env frames.
        updates (int): Learner updates.
        wait (float, optional): The learner's total wait for batches
            (``TrainingCollection.wait_seconds``). Defaults to ``0.0``.

    Examples:
        >>> LogMark(time=10.0, frames=400, updates=50)
        LogMark(time=10.0, frames=400, updates=50, wait=0.0)
    """

    time: float
    frames: int
    updates: int
    wait: float = 0.0


def loop_scalars(
    counters: RunCounters,
    last: LogMark,
    now: LogMark,
    train_returns: list[float],
    metrics: TensorDictBase | None,
) -> dict[str, float]:
    """The scalars of one log line, rates measured from ``last`` to ``now``.

    Args:
        counters (RunCounters): Where the run stands (updates, skipped updates, env
            faults, agent steps).
        last (LogMark): The previous log line's mark.
        now (LogMark): This one's (``updates`` is ``counters.updates``).
        train_returns (list[float]): Returns of the training episodes that ended since ``last``.
        metrics (TensorDictBase or None): The latest update's metrics; each scalar
            entry is read here, one host sync per log line, not per update.

    Returns:
        ``{"fps", "updates_per_second", "updates", "skipped_updates", "env_faults",
        "updates_per_agent_step", "learner_wait_fraction"}``, plus
        ``"train/episode_return"`` and ``"train/<metric>"`` when there are any.

    Examples:
        >>> from torchrl_r2.training.progress import Schedules
        >>> from torchrl_r2.training.frames import FrameStream
        >>> from torchrl_r2.training.guard import NonFiniteGuard
        >>> from torchrl_r2.training import RunConfig
        >>> counters = RunCounters(Schedules.from_config(RunConfig()), FrameStream(1, "pixels"), NonFiniteGuard())
        >>> counters.updates, counters.agent_steps = 10, 40
        >>> scalars = loop_scalars(counters, LogMark(0.0, 0, 0), LogMark(2.0, 80, 10, wait=0.5), [1.0, 3.0], None)
        >>> scalars["fps"], scalars["updates_per_second"], scalars["learner_wait_fraction"]
        (40.0, 5.0, 0.25)
        >>> scalars["updates_per_agent_step"], scalars["train/episode_return"]
        (0.25, 2.0)
    """
    elapsed = max(now.time - last.time, 1e-9)
    scalars = {
        "fps": (now.frames - last.frames) / elapsed,
        "updates_per_second": (now.updates - last.updates) / elapsed,
        "updates": float(counters.updates),
        "skipped_updates": float(counters.guard.skipped),
        "env_faults": float(counters.env_faults),
        # The measured train ratio (target: config.train.updates_per_step) and the learner's wait for data.
        "updates_per_agent_step": counters.updates / max(counters.agent_steps, 1),
        "learner_wait_fraction": (now.wait - last.wait) / elapsed,
    }
    if train_returns:
        scalars["train/episode_return"] = float(np.mean(train_returns))
    if metrics is not None:
        # One host sync per log interval, not per update.
        scalars.update({f"train/{k}": float(v) for k, v in metrics.items() if v.numel() == 1})
    return scalars


def finished_returns(data: TensorDictBase, running: torch.Tensor) -> list[float]:
    """The returns of the training episodes that end in a collector batch; ``running`` carries the open ones.

    Args:
        data (TensorDictBase): ``(N, t)`` batch with ``("next", "reward")`` and ``("next", "done")``.
        running (torch.Tensor): ``(N,)`` return so far of each env's open episode,
            updated in place.

    Returns:
        The finished episodes' returns, env by env, in step order within an env.

    Examples:
        >>> from tensordict import TensorDict
        >>> data = TensorDict({("next", "reward"): torch.ones(2, 3, 1),
        ...                    ("next", "done"): torch.tensor([[False, True, False], [False] * 3]).unsqueeze(-1)},
        ...                   [2, 3])
        >>> running = torch.tensor([5.0, 0.0])
        >>> finished_returns(data, running), running.tolist()
        ([7.0], [1.0, 3.0])
    """
    # (N, t) cumulative rewards; only the (few) episode ends are visited in Python.
    cumulative = data.get(("next", "reward")).reshape(*data.batch_size).cumsum(1)
    done = data.get(("next", "done")).reshape(*data.batch_size)
    # (N,) cumulative reward at each env's last episode end in this batch
    consumed = torch.zeros_like(running)
    finished = []
    for env, step in done.nonzero().tolist():
        finished.append(float(running[env] + cumulative[env, step] - consumed[env]))
        running[env] = 0
        consumed[env] = cumulative[env, step]
    running += cumulative[:, -1] - consumed
    return finished
