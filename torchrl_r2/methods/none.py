"""Dreamer without decoder: the paper's ablation with no representation loss at all.

The method ``model/method=none``: no network of its own and no setting but its name
(:class:`~torchrl_r2.settings.NoRepresentationSettings`); its loss is
:class:`~torchrl_r2.objectives.DecoderFreeWorldModelLoss`, the shared terms alone.
"""

from __future__ import annotations

from tensordict.nn import TensorDictSequential
from torch import nn
from torchrl.objectives import LossModule

from torchrl_r2.methods.registry import RepresentationMethod, register_method
from torchrl_r2.objectives.decoder_free import DecoderFreeWorldModelLoss
from torchrl_r2.settings import NoRepresentationSettings, WorldModelWeights

__all__ = ["NO_REPRESENTATION"]


def _no_representation(
    world_model: TensorDictSequential, nets: nn.Module, settings: NoRepresentationSettings, weights: WorldModelWeights
) -> LossModule:
    return DecoderFreeWorldModelLoss(world_model, weights=weights)


#: The method's registry entry.
NO_REPRESENTATION = register_method(
    RepresentationMethod(NoRepresentationSettings, "Dreamer without decoder", _no_representation)
)
