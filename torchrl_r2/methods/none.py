"""Dreamer without decoder: the paper's ablation with no representation loss at all.

The method registered as ``rep_loss="none"``: no head and no settings;
:class:`~torchrl_r2.objectives.BarlowTwinsWorldModelLoss` with ``lambda_barlow=0``,
which then computes no Barlow Twins term (its entry is zero).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from tensordict.nn import TensorDictSequential
from torchrl.objectives import LossModule

from torchrl_r2.loss_settings import WorldModelWeights
from torchrl_r2.methods.registry import RepresentationMethod, register_method
from torchrl_r2.objectives.world_model import BarlowTwinsWorldModelLoss

if TYPE_CHECKING:
    from torchrl_r2.modules.world_model import DreamerNets

__all__ = ["NO_REPRESENTATION"]


def _no_representation(
    world_model: TensorDictSequential, nets: DreamerNets, settings: None, weights: WorldModelWeights
) -> LossModule:
    return BarlowTwinsWorldModelLoss(world_model, lambda_barlow=0.0, weights=weights)


#: The method's registry entry.
NO_REPRESENTATION = register_method(RepresentationMethod("none", "Dreamer without decoder", _no_representation))
