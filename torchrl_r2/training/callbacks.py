"""Callbacks of the training loop: after each collect, each learner update and each evaluation.

A benchmark, a guard or a logger subscribes to the loop instead of overriding the
Trainer's private methods (DreamerV3's ``driver.on_step``). Three events:

- ``"collect"``: a collector batch was counted and its frame rows written into
  replay, before the learner trains on it;
- ``"update"``: a learner update was applied (a skipped, non-finite one is not);
- ``"evaluate"``: an evaluation was recorded into the history (periodic, final,
  or one that came back from the evaluation process).

With no callback registered for an event, emitting it costs one dict lookup: no
:class:`LoopEvent` is built. The loop adds no host sync for its callbacks: an
update's metrics stay on the learner's device, and reading one (``float(v)``) is
the callback's own sync.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from tensordict import TensorDictBase

__all__ = ["EVENTS", "LoopCallbacks", "LoopEvent"]

#: The events of the training loop, in the order one loop step emits them.
EVENTS = ("collect", "update", "evaluate")


@dataclass(frozen=True)
class LoopEvent:
    """What a loop callback receives.

    Args:
        event (str): ``"collect"``, ``"update"`` or ``"evaluate"``.
        frames (int): Env frames so far (``Trainer.frames``, after the batch for ``"collect"``).
        updates (int): Learner updates applied so far (the one just applied included).
        batch (TensorDictBase, optional): ``"collect"``: the collector batch as stored,
            ``(N, t)``; ``"update"``: the learner batch ``(B, T + 1)`` on the learner's
            device. Defaults to ``None``.
        metrics (TensorDictBase, optional): ``"update"``: the update's metrics, on the
            learner's device. Defaults to ``None``.
        record (dict, optional): ``"evaluate"``: the history entry (``{"frames",
            "episodes", "return_mean", ...}``, its ``"frames"`` the frame count the
            evaluation was asked for). Defaults to ``None``.

    Examples:
        >>> LoopEvent("collect", frames=8, updates=0)
        LoopEvent(event='collect', frames=8, updates=0, batch=None, metrics=None, record=None)
    """

    event: str
    frames: int
    updates: int
    batch: TensorDictBase | None = None
    metrics: TensorDictBase | None = None
    record: dict | None = None


class LoopCallbacks:
    """The callbacks registered for each event of :data:`EVENTS`, called in registration order.

    Examples:
        >>> callbacks, seen = LoopCallbacks(), []
        >>> callbacks.add("update", lambda info: seen.append((info.event, info.updates)))
        >>> callbacks.emit("collect", frames=8, updates=0)  # no callback: nothing is built
        >>> callbacks.emit("update", frames=8, updates=1)
        >>> seen
        [('update', 1)]
        >>> callbacks.add("updated", print)
        Traceback (most recent call last):
            ...
        ValueError: unknown loop event 'updated'; choose one of ('collect', 'update', 'evaluate').
    """

    def __init__(self):
        self._registered: dict[str, list[Callable[[LoopEvent], None]]] = {event: [] for event in EVENTS}

    def add(self, event: str, callback: Callable[[LoopEvent], None]) -> None:
        """Call ``callback(LoopEvent)`` after each ``event``.

        Args:
            event (str): One of :data:`EVENTS`.
            callback (Callable[[LoopEvent], None]): Called in the loop's process;
                an exception it raises ends the run.
        """
        if event not in self._registered:
            raise ValueError(f"unknown loop event {event!r}; choose one of {EVENTS}.")
        self._registered[event].append(callback)

    def emit(self, event: str, **fields) -> None:
        """Call ``event``'s callbacks with ``LoopEvent(event, **fields)``; nothing is built without one."""
        callbacks = self._registered[event]
        if callbacks:
            info = LoopEvent(event, **fields)
            for callback in callbacks:
                callback(info)
