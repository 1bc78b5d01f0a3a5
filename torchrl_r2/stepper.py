"""The learner's update stepper: TorchRL's, with bfloat16 autocast on CPU too and a non-finite guard.

Why it replaces :class:`torchrl.trainers.algorithms.DreamerV3OptimizationStepper`:
TorchRL opens ``torch.autocast(..., enabled=mixed_precision and device == "cuda")``
around the loss, a *disabled* autocast region on CPU that also switches off any
outer ``torch.autocast("cpu")``. On CPUs with bf16 matrix units the 12M update
runs about 40% faster in bf16 (8.0-9.8 against 14.4-14.6 CPU-s measured here,
``benchmarks/RESULTS.md``), so this subclass honours ``mixed_precision`` on every
device. With a ``guard`` (:class:`torchrl_r2.training.guard.NonFiniteGuard`) an
update whose batch, losses or gradient norm is not finite is skipped before the
optimiser step. Everything else (the step's control flow, compile, CUDA graphs,
warm-up, checkpoints) is TorchRL's.

How the guard sits around TorchRL's ``step``: TorchRL runs the forward/backward,
checks that gradients exist, then calls ``optimizer.step()``, the target update
and writes ``replay_context``. The guard is an optimiser *step pre-hook*
(``torch.optim.Optimizer.register_step_pre_hook``), so it runs exactly between
the backward pass and the optimiser step. A failed check raises
:class:`SkippedUpdate` out of the hook: TorchRL's ``step`` stops there, before
the optimiser, the target updaters and the ``replay_context`` write, and
:meth:`R2DreamerStepper.step` turns it into the skipped update's metrics.

The stepper runs one target updater after each optimiser step;
:class:`TargetUpdaters` chains several (the slow critic's ``SoftUpdate`` and,
for DreamerPro, :class:`~torchrl_r2.objectives.DreamerProUpdater`).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Protocol

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.objectives.utils import TargetNetUpdater

from torchrl_r2._torchrl_compat import OptimizationStepperHooks
from torchrl_r2.profiling import phase_scope

__all__ = ["R2DreamerStepper", "SkippedUpdate", "TargetUpdaters", "UpdateGuard"]


class UpdateGuard(Protocol):
    """What the stepper asks of a guard (:class:`torchrl_r2.training.guard.NonFiniteGuard` is one).

    Typed by what it does, so that the learner needs no import of the training package.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_r2.training.guard import NonFiniteGuard
        >>> guard: UpdateGuard = NonFiniteGuard()
        >>> bool(guard.finite(TensorDict(), TensorDict(loss=torch.tensor(1.0)), torch.tensor(2.0)))
        True
    """

    def finite(self, batch: TensorDictBase, losses: TensorDictBase, grad_norm: torch.Tensor) -> torch.Tensor:
        """A ``()`` bool tensor: is everything the update read and computed finite."""

    def record(
        self,
        finite: bool,
        batch: TensorDictBase,
        losses: TensorDictBase,
        grad_norm: torch.Tensor,
        named_parameters: Iterable[tuple[str, torch.Tensor]],
    ) -> bool:
        """Note the update's outcome; ``False`` skips it."""


class SkippedUpdate(Exception):
    """Raised by the guard's optimiser pre-hook to stop TorchRL's ``step`` before the optimiser step.

    :meth:`R2DreamerStepper.step` catches it; it never reaches the caller.
    """


@dataclass
class _GuardedUpdate:
    """The update in flight: its batch (the loss module's inputs) and, once checked, its gradient norm."""

    batch: TensorDictBase
    grad_norm: torch.Tensor | None = None


class R2DreamerStepper(OptimizationStepperHooks):
    """``DreamerV3OptimizationStepper`` with bfloat16 autocast on CPU and an optional non-finite guard.

    Args and keyword args are those of
    :class:`~torchrl.trainers.algorithms.DreamerV3OptimizationStepper`, plus:

    Keyword Args:
        guard (NonFiniteGuard, optional): Checks each update before the optimiser
            step (one host sync per update). A failed check skips the update: the
            parameters, the optimiser, the slow critic and the loss module's buffers
            keep their values, no ``replay_context`` is written, and the metrics
            carry the non-finite values. The metrics also gain ``grad_norm`` (the
            global L2 norm before clipping). Defaults to ``None`` (TorchRL's step).
        parameter_names (nn.Module, optional): Module whose parameter names the
            guard's reports use (``make_agent`` passes the :class:`DreamerNets`).
            Defaults to the loss module.

    Under ``mixed_precision=True`` the forward pass runs in ``torch.autocast(device,
    torch.bfloat16)``: matrix products and convolutions in bf16, parameters,
    gradients and optimiser state in fp32. The losses cast their logits to fp32
    before two-hot, Bernoulli and Barlow Twins terms where this package computes
    them.

    Examples:
        >>> from torchrl_r2 import R2DreamerConfig, make_agent, make_sample
        >>> cfg = R2DreamerConfig(size="tiny", imagination_horizon=2)
        >>> agent = make_agent(cfg, action_dim=1, mixed_precision=True)
        >>> metrics = agent.update(make_sample(cfg, action_dim=1, batch=2, length=3))
        >>> metrics["loss_model_barlow"].dtype
        torch.float32
    """

    def __init__(self, *args, guard: UpdateGuard | None = None, parameter_names: nn.Module | None = None, **kwargs):
        super().__init__(*args, **kwargs)
        self.guard = guard
        self.parameter_names = parameter_names
        # The detached output of the latest forward/backward pass, which the guard checks.
        self._losses: TensorDictBase | None = None
        self._update: _GuardedUpdate | None = None
        self._saved_buffers: list[torch.Tensor] | None = None
        if guard is not None:
            self.optimizer.register_step_pre_hook(self._check_before_optimizer_step)

    def forward_backward(self, sample: TensorDictBase) -> TensorDictBase:
        """TorchRL's forward/backward pass, with the bf16 autocast on every device, keeping its losses.

        TorchRL has no public way to change the autocast region or to see the
        losses before the optimiser step, so this replaces the one method that
        TorchRL compiles and captures as the update (its private ``_forward_backward``,
        reached through :class:`~torchrl_r2._torchrl_compat.OptimizationStepperHooks`;
        ``DreamerV3OptimizationStepper`` builds ``torch.compile`` and ``CudaGraphModule``
        around it in ``warmup``).
        It keeps the detached output for the guard: eagerly and under
        ``torch.compile`` it is set on every call; under CUDA-graph capture the
        assignment runs once, at capture, and holds the graph's output tensors,
        which every replay rewrites, so it still reads the current update's values.
        """
        reference = sample.get(self.loss_module.in_keys[0])
        with torch.autocast(device_type=reference.device.type, dtype=torch.bfloat16, enabled=self.mixed_precision):
            losses = self.loss_module(sample)
            total = sum(value for key, value in losses.items() if isinstance(key, str) and key.startswith("loss_"))
        # Eagerly the gradients are dropped rather than zeroed (no zero_ per tensor, and the
        # backward pass stores each gradient instead of adding it to zeros); a compiled or
        # CUDA-graphed step keeps TorchRL's zeroing, whose gradient tensors the capture reuses.
        self.optimizer.zero_grad(set_to_none=not any(self.resolve(reference.device)))
        with phase_scope("backward"):
            total.backward()
        self._losses = losses.detach()
        return self._losses

    def step(self, trainer, sub_batch: TensorDictBase) -> TensorDictBase:
        """TorchRL's update; with a guard, skipped when anything it checks is not finite."""
        if self.guard is None:
            return super().step(trainer, sub_batch)
        if trainer is not None:
            raise ValueError("A guarded R2DreamerStepper is driven by agent.update (trainer=None).")
        # What the forward pass may move (the return normaliser): target copies (slow critic,
        # DreamerPro's EMA encoder) change only in target updaters, which a skipped update never runs.
        buffers = [b for name, b in self.loss_module.named_buffers() if b.is_floating_point() and "target_" not in name]
        self._save_buffers(buffers)
        self._update = update = _GuardedUpdate(sub_batch.select(*self.loss_module.in_keys, strict=False))
        try:
            metrics = super().step(None, sub_batch)
        except SkippedUpdate:
            # The forward pass moved running statistics (the return normaliser) with bad values.
            torch._foreach_copy_(buffers, self._saved_buffers)
            # A copy: under CUDA-graph replay these tensors are the graph's outputs, rewritten by the next update.
            losses = self._losses
            metrics = losses.select(*(k for k, v in losses.items() if isinstance(v, torch.Tensor))).clone()
        finally:
            self._update = None
        metrics.set("grad_norm", update.grad_norm.detach())
        return metrics

    def _check_before_optimizer_step(self, optimizer: torch.optim.Optimizer, args, kwargs) -> None:
        """The guard, as an optimiser step pre-hook: raise :class:`SkippedUpdate` on a non-finite update.

        It acts only inside :meth:`step`; an ``optimizer.step()`` elsewhere is left alone.
        """
        update = self._update
        if update is None:
            return
        grads = [p.grad for group in optimizer.param_groups for p in group["params"] if p.grad is not None]
        # () global L2 norm of the gradients, before AGC
        update.grad_norm = torch.nn.utils.get_total_norm(grads)
        finite = bool(self.guard.finite(update.batch, self._losses, update.grad_norm))  # the one host sync
        names = self.parameter_names if self.parameter_names is not None else self.loss_module
        if not self.guard.record(finite, update.batch, self._losses, update.grad_norm, names.named_parameters()):
            raise SkippedUpdate

    def _save_buffers(self, buffers: list[torch.Tensor]) -> None:
        saved = self._saved_buffers
        if (
            saved is None
            or len(saved) != len(buffers)
            or any(s.shape != b.shape or s.device != b.device for s, b in zip(saved, buffers))
        ):
            self._saved_buffers = [b.detach().clone() for b in buffers]
        else:
            torch._foreach_copy_(saved, buffers)


class TargetUpdaters:
    """Several target updaters used as one: ``step`` and the state dicts go to each, in order.

    Args:
        *updaters (TargetNetUpdater): At least one, e.g. the slow critic's
            :class:`~torchrl.objectives.SoftUpdate` and a
            :class:`~torchrl_r2.objectives.DreamerProUpdater`.

    Examples:
        >>> from torchrl_r2 import R2DreamerConfig, make_agent
        >>> agent = make_agent(R2DreamerConfig(size="tiny", method="dreamerpro"), action_dim=1)
        >>> [type(u).__name__ for u in agent.stepper.target_updater.updaters]
        ['SoftUpdate', 'DreamerProUpdater']
    """

    def __init__(self, *updaters: TargetNetUpdater):
        if not updaters:
            raise ValueError("TargetUpdaters needs at least one updater, got none.")
        self.updaters = updaters

    def step(self) -> None:
        """Step every updater, in order."""
        for updater in self.updaters:
            updater.step()

    def state_dict(self) -> dict:
        """``{"updaters": [state of each updater]}``."""
        return {"updaters": [updater.state_dict() for updater in self.updaters]}

    def load_state_dict(self, state_dict: dict) -> None:
        """Restore :meth:`state_dict` output (same number of updaters)."""
        states = state_dict["updaters"]
        if len(states) != len(self.updaters):
            raise ValueError(f"state_dict holds {len(states)} updater states, this chain has {len(self.updaters)}.")
        for updater, state in zip(self.updaters, states):
            updater.load_state_dict(state)
