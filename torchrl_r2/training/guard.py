"""Skip learner updates that would write NaN or inf into the parameters.

One non-finite value that reaches the optimiser (a NaN reward in replay, an
overflowing loss, an exploding gradient) spreads through the LaProp moments into
every parameter within a step, and the run never recovers. The
:class:`NonFiniteGuard` runs between the backward pass and the optimiser step of
:class:`torchrl_r2.stepper.R2DreamerStepper`. It folds three checks into one
device boolean: every floating-point entry of the batch, every ``loss_*`` term
and the global gradient norm. It then reads that boolean once per update, which is
the only host sync it adds. When the check fails, the stepper restores the loss
module's buffers (the return normaliser's EMA moves during the forward pass) and
leaves the parameters, the optimiser and the slow critic as they were. The guard
logs the non-finite terms (found on this slow path only). After
``max_consecutive_skips`` skipped updates in a row it raises
:class:`NonFiniteUpdateError`. The Trainer then stops without writing a
checkpoint, so the last good one stays the latest.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable

import torch
from tensordict import TensorDictBase
from torch import nn

__all__ = ["NonFiniteGuard", "NonFiniteUpdateError", "non_finite_entries"]

log = logging.getLogger(__name__)

# Offending names listed in one report, at most.
_REPORT_LIMIT = 3


class NonFiniteUpdateError(RuntimeError):
    """Raised after too many consecutive non-finite updates, or for a non-finite model state."""


def _floating(tensordict: TensorDictBase) -> list[tuple[object, torch.Tensor]]:
    return [
        (key, value)
        for key, value in tensordict.items(include_nested=True, leaves_only=True)
        if isinstance(value, torch.Tensor) and value.is_floating_point()
    ]


def non_finite_entries(named: Iterable[tuple[object, torch.Tensor]]) -> list[str]:
    """Describe each tensor that holds a NaN or an inf (host syncs: the slow path only).

    Args:
        named (iterable of (name, Tensor)): e.g. ``module.named_parameters()`` or
            ``tensordict.items(True, True)``; non-floating tensors and ``None`` are skipped.

    Returns:
        ``["name (3 of 8 non-finite: nan)", ...]`` for the offending tensors, in order.

    Examples:
        >>> import torch
        >>> non_finite_entries([("a", torch.ones(2)), ("b", torch.tensor([1.0, float("inf")]))])
        ['b (1 of 2 non-finite: inf)']
    """
    found = []
    for name, value in named:
        if not isinstance(value, torch.Tensor) or not value.is_floating_point():
            continue
        bad = ~torch.isfinite(value.detach())
        count = int(bad.sum())
        if count:
            kinds = [kind for kind, hit in (("nan", value.isnan().any()), ("inf", value.isinf().any())) if hit]
            found.append(f"{name} ({count} of {value.numel()} non-finite: {'/'.join(kinds)})")
    return found


class NonFiniteGuard:
    """Decide, once per update and before the optimiser step, whether the update is finite.

    Args:
        max_consecutive_skips (int, optional): Skipped updates in a row that stop
            the run with :class:`NonFiniteUpdateError` (``K``). Defaults to ``10``.

    Attributes:
        skipped (int): Updates skipped so far (checkpointed by the Trainer).
        consecutive (int): Current run of skipped updates.
        last_skipped (bool): Whether the latest update was skipped.
        last_report (str): The offending terms of the latest skipped update.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> guard = NonFiniteGuard(max_consecutive_skips=2)
        >>> batch = TensorDict({"reward": torch.tensor([[1.0, float("nan")]])}, [1, 2])
        >>> losses = TensorDict({"loss_model_reward": torch.tensor(0.5)})
        >>> flag = guard.finite(batch, losses, grad_norm=torch.tensor(1.0))
        >>> guard.record(bool(flag), batch, losses, torch.tensor(1.0), [])
        False
        >>> guard.skipped, guard.last_report
        (1, 'batch: reward (1 of 2 non-finite: nan)')
    """

    def __init__(self, max_consecutive_skips: int = 10):
        if isinstance(max_consecutive_skips, bool) or not isinstance(max_consecutive_skips, int):
            raise TypeError(f"max_consecutive_skips must be an int, got {max_consecutive_skips!r}.")
        if max_consecutive_skips < 1:
            raise ValueError(f"max_consecutive_skips must be >= 1, got {max_consecutive_skips}.")
        self.max_consecutive_skips = max_consecutive_skips
        self.skipped = 0
        self.consecutive = 0
        self.last_skipped = False
        self.last_report = ""

    @staticmethod
    def finite(batch: TensorDictBase, losses: TensorDictBase, grad_norm: torch.Tensor) -> torch.Tensor:
        """Return a ``()`` bool on the batch's device: all batch floats, losses and the norm finite.

        No host sync: the caller reads the result once.
        """
        # One reduction per tensor, then one over the flags.
        flags = [value.isfinite().all() for _, value in _floating(batch)]
        terms = [value for key, value in losses.items() if isinstance(key, str) and key.startswith("loss_")]
        if terms:
            flags.append(torch.stack([term.float() for term in terms]).isfinite().all())
        flags.append(grad_norm.isfinite().all())
        return torch.stack([flag.to(grad_norm.device) for flag in flags]).all()

    def record(
        self,
        finite: bool,
        batch: TensorDictBase,
        losses: TensorDictBase,
        grad_norm: torch.Tensor,
        named_parameters: Iterable[tuple[str, nn.Parameter]],
    ) -> bool:
        """Count the update; on a skip, log the offending terms. Returns ``finite``.

        Raises:
            NonFiniteUpdateError: on the ``max_consecutive_skips``-th skip in a row.
        """
        self.last_skipped = not finite
        if finite:
            self.consecutive = 0
            return True
        self.skipped += 1
        self.consecutive += 1
        self.last_report = self.describe(batch, losses, grad_norm, named_parameters)
        log.warning(
            "learner update skipped (non-finite; %d in a row, %d in total): %s",
            self.consecutive,
            self.skipped,
            self.last_report,
        )
        if self.consecutive >= self.max_consecutive_skips:
            raise NonFiniteUpdateError(
                f"{self.consecutive} consecutive learner updates were non-finite "
                f"(max_consecutive_skips={self.max_consecutive_skips}); the latest: {self.last_report}. "
                "No parameter was changed by them."
            )
        return False

    @staticmethod
    def describe(
        batch: TensorDictBase,
        losses: TensorDictBase,
        grad_norm: torch.Tensor,
        named_parameters: Iterable[tuple[str, nn.Parameter]],
    ) -> str:
        """Name the non-finite batch entries, loss terms, gradient norm and parameter gradients."""
        parts = []
        for where, named in (
            ("batch", _floating(batch)),
            ("loss", [(k, v) for k, v in losses.items() if isinstance(k, str) and k.startswith("loss_")]),
            ("grad", [("grad_norm", grad_norm)]),
            ("gradient of", [(name, p.grad) for name, p in named_parameters]),
        ):
            found = non_finite_entries((_name(key), value) for key, value in named)
            if found:
                more = f" and {len(found) - _REPORT_LIMIT} more" if len(found) > _REPORT_LIMIT else ""
                parts.append(f"{where}: {', '.join(found[:_REPORT_LIMIT])}{more}")
        return "; ".join(parts) or "no non-finite term found on inspection"

    @staticmethod
    def check_module(module: nn.Module, what: str = "model") -> None:
        """Raise :class:`NonFiniteUpdateError` naming any non-finite parameter or buffer.

        The Trainer calls it before each checkpoint, so a broken state never replaces a good one.
        """
        tensors = [*module.named_parameters(), *module.named_buffers()]
        flags = [t.detach().isfinite().all() for _, t in tensors if t.is_floating_point()]
        if flags and not bool(torch.stack(flags).all()):
            found = non_finite_entries(tensors)
            raise NonFiniteUpdateError(
                f"the {what} state is not finite ({', '.join(found[:_REPORT_LIMIT])}); "
                "refusing to write it as a checkpoint."
            )

    def state_dict(self) -> dict:
        """The skip counters."""
        return {"skipped": self.skipped, "consecutive": self.consecutive}

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict` output."""
        self.skipped, self.consecutive = state["skipped"], state["consecutive"]


def _name(key) -> str:
    return key if isinstance(key, str) else str(tuple(key))
