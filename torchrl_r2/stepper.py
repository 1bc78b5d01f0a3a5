"""The learner's update stepper: TorchRL's, with bfloat16 autocast on CPU too.

Why it replaces :class:`torchrl.trainers.algorithms.DreamerV3OptimizationStepper`:
TorchRL opens ``torch.autocast(..., enabled=mixed_precision and device == "cuda")``
around the loss, a *disabled* autocast region on CPU that also switches off any
outer ``torch.autocast("cpu")``. On CPUs with bf16 matrix units the 12M update
runs about 40% faster in bf16 (8.0-9.8 against 14.4-14.6 CPU-s measured here,
``benchmarks/RESULTS.md``), so this subclass honours ``mixed_precision`` on every
device. Everything else (compile, CUDA graphs, warm-up, checkpoints) is TorchRL's.

The stepper runs one target updater after each optimiser step;
:class:`TargetUpdaters` chains several (the slow critic's ``SoftUpdate`` and,
for DreamerPro, :class:`~torchrl_r2.objectives.DreamerProUpdater`).
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.objectives.utils import TargetNetUpdater
from torchrl.trainers.algorithms import DreamerV3OptimizationStepper

__all__ = ["R2DreamerStepper", "TargetUpdaters"]


class R2DreamerStepper(DreamerV3OptimizationStepper):
    """``DreamerV3OptimizationStepper`` whose ``mixed_precision`` (bfloat16) also applies on CPU.

    Args and keyword args are those of
    :class:`~torchrl.trainers.algorithms.DreamerV3OptimizationStepper`. Under
    ``mixed_precision=True`` the forward pass runs in ``torch.autocast(device,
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

    def _forward_backward(self, sample: TensorDictBase) -> TensorDictBase:
        reference = sample.get(self.loss_module.in_keys[0])
        with torch.autocast(
            device_type=reference.device.type, dtype=torch.bfloat16, enabled=self.mixed_precision
        ):
            losses = self.loss_module(sample)
            total = sum(
                value for key, value in losses.items() if isinstance(key, str) and key.startswith("loss_")
            )
        self.optimizer.zero_grad(set_to_none=False)
        total.backward()
        return losses.detach()


class TargetUpdaters:
    """Several target updaters used as one: ``step`` and the state dicts go to each, in order.

    Args:
        *updaters (TargetNetUpdater): At least one, e.g. the slow critic's
            :class:`~torchrl.objectives.SoftUpdate` and a
            :class:`~torchrl_r2.objectives.DreamerProUpdater`.

    Examples:
        >>> from torchrl_r2 import R2DreamerConfig, make_agent
        >>> agent = make_agent(R2DreamerConfig(size="tiny", rep_loss="dreamerpro"), action_dim=1)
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
            raise ValueError(
                f"state_dict holds {len(states)} updater states, this chain has {len(self.updaters)}."
            )
        for updater, state in zip(self.updaters, states):
            updater.load_state_dict(state)
