"""Where a training run stands: its counters and its schedules, saved and restored as one object.

:class:`RunCounters` is what a checkpoint's ``"counters"`` entry holds. Each of its
fields is saved under its own name (the schedules under ``"next"``): numbers as they
are, the schedules, the frame stream and the guard through their own ``state_dict``.
So a counter is declared once, and a checkpoint saves and restores every one of them.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

from torchrl_r2.training.frames import FrameStream
from torchrl_r2.training.guard import NonFiniteGuard
from torchrl_r2.training.run_config import RunConfig

__all__ = ["Every", "RunCounters", "Schedules"]

# Field metadata: kept by the running process only, never saved.
_LOCAL = {"saved": False}


@dataclass
class Every:
    """A schedule in env frames: due once ``frames`` reaches ``next``; running it moves ``next`` on by ``interval``.

    Args:
        interval (int): Frames between two runs.
        next (int): The frame count at which it is next due.

    Examples:
        >>> log = Every(interval=100, next=100)
        >>> log.due(60), log.due(120)
        (False, True)
        >>> log.ran(120)
        >>> log.next
        220
    """

    interval: int
    next: int

    def due(self, frames: int) -> bool:
        """Whether the schedule is due at ``frames``."""
        return frames >= self.next

    def ran(self, frames: int) -> None:
        """Record a run at ``frames``: the next one is due ``interval`` frames later."""
        self.next = frames + self.interval


@dataclass
class Schedules:
    """The run's three schedules: evaluation (first at frame 0), logging and checkpoints.

    Args:
        eval (Every): Periodic evaluation (``eval.every``).
        log (Every): Metrics (``log_every``).
        checkpoint (Every): Checkpoints (``checkpoint_every``).

    Examples:
        >>> from torchrl_r2.training import CheckpointSettings, EvalSettings, LoggerSettings, RunConfig
        >>> config = RunConfig(eval=EvalSettings(every=50), logger=LoggerSettings(log_every=10),
        ...                      checkpoint=CheckpointSettings(every=200))
        >>> schedules = Schedules.from_config(config)
        >>> schedules.state_dict()
        {'eval': 0, 'log': 10, 'checkpoint': 200}
    """

    eval: Every
    log: Every
    checkpoint: Every

    @classmethod
    def from_config(cls, train: RunConfig) -> Schedules:
        """The schedules of a new run: an evaluation at once, the first log and checkpoint one interval in."""
        return cls(
            eval=Every(train.eval.every, 0),
            log=Every(train.logger.log_every, train.logger.log_every),
            checkpoint=Every(train.checkpoint.every, train.checkpoint.every),
        )

    def state_dict(self) -> dict[str, int]:
        """``{name: next}`` for each schedule."""
        return {f.name: getattr(self, f.name).next for f in fields(self)}

    def load_state_dict(self, state: dict[str, int]) -> None:
        """Restore :meth:`state_dict` output in place (the intervals stay this run's)."""
        for f in fields(self):
            getattr(self, f.name).next = state[f.name]


@dataclass
class RunCounters:
    """The counters of a training run, its schedules, the frame stream and the guard: all a resume continues from.

    Besides these, a checkpoint holds the learner, the update ratio, replay, the
    evaluation history, the random state and the logger.

    Args:
        schedules (Schedules): Saved under ``"next"``.
        stream (FrameStream): The collector-to-replay stream (per-env row counts
            and each env's newest frame, not yet in replay).
        guard (NonFiniteGuard): The skip counts.
        frames (int): Env frames so far (agent steps x action repeat).
        agent_steps (int): Agent steps over all training envs.
        updates (int): Learner updates applied (skipped ones not counted).
        episodes (int): Training episodes finished.
        env_faults (int): Training-env failures survived.
        learning (bool): Whether updates have started (every env's stream held a
            full slice).
        traj_offset (int): Added to the collector's episode ids, which restart at 0
            with every collector, to keep them unique over the run. Saved as the
            offset the resumed run needs: one past the largest id handed to replay.
        episode_end (int): One past the largest episode id handed to replay (not
            saved: it is the saved ``traj_offset``).

    Examples:
        >>> from torchrl_r2.training import LoggerSettings, RunConfig
        >>> train = RunConfig(logger=LoggerSettings(log_every=100))
        >>> def new():
        ...     return RunCounters(Schedules.from_config(train), FrameStream(2, "pixels"), NonFiniteGuard())
        >>> counters = new()
        >>> counters.frames, counters.episode_end = 40, 3
        >>> resumed = new()
        >>> resumed.load_state_dict(counters.state_dict())
        >>> resumed.frames, resumed.traj_offset, resumed.schedules.log.next
        (40, 3, 100)
    """

    schedules: Schedules = field(metadata={"key": "next"})
    stream: FrameStream
    guard: NonFiniteGuard
    frames: int = 0
    agent_steps: int = 0
    updates: int = 0
    episodes: int = 0
    env_faults: int = 0
    learning: bool = False
    traj_offset: int = 0
    episode_end: int = field(default=0, metadata=_LOCAL)

    def state_dict(self) -> dict:
        """Every saved field under its key; the schedules, stream and guard as their own ``state_dict``."""
        state = {}
        for f in _saved_fields(self):
            value = getattr(self, f.name)
            state[_key(f)] = value.state_dict() if hasattr(value, "state_dict") else value
        state["traj_offset"] = max(self.traj_offset, self.episode_end)
        return state

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict` output; the schedules, stream and guard are restored in place."""
        for f in _saved_fields(self):
            value = getattr(self, f.name)
            if hasattr(value, "load_state_dict"):
                value.load_state_dict(state[_key(f)])
            else:
                setattr(self, f.name, state[_key(f)])
        self.episode_end = self.traj_offset


def _saved_fields(counters: RunCounters) -> list:
    return [f for f in fields(counters) if f.metadata.get("saved", True)]


def _key(f) -> str:
    return f.metadata.get("key", f.name)
