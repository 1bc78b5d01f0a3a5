"""Dreamer-InfoNCE: the contrastive baseline, InfoNCE in place of Barlow Twins.

The method ``model/method=infonce``: R2-Dreamer's projector
(:data:`~torchrl_r2.methods.r2dreamer.PROJECTOR`) and
:class:`~torchrl_r2.objectives.InfoNCEWorldModelLoss` built from
:class:`~torchrl_r2.settings.InfoNCESettings`.
"""

from __future__ import annotations

from tensordict.nn import TensorDictSequential
from torch import nn
from torchrl.objectives import LossModule

from torchrl_r2.methods.r2dreamer import PROJECTOR
from torchrl_r2.methods.registry import RepresentationMethod, register_method
from torchrl_r2.objectives.infonce import InfoNCEWorldModelLoss
from torchrl_r2.settings import InfoNCESettings, WorldModelWeights

__all__ = ["INFONCE"]


def _info_nce(
    world_model: TensorDictSequential, nets: nn.Module, settings: InfoNCESettings, weights: WorldModelWeights
) -> LossModule:
    return InfoNCEWorldModelLoss(world_model, settings=settings, weights=weights)


#: The method's registry entry.
INFONCE = register_method(RepresentationMethod(InfoNCESettings, "Dreamer-InfoNCE", _info_nce, (PROJECTOR,)))
