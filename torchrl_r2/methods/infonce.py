"""Dreamer-InfoNCE: the contrastive baseline, InfoNCE in place of Barlow Twins.

The method registered as ``rep_loss="infonce"``: R2-Dreamer's projector
(:data:`~torchrl_r2.methods.r2dreamer.PROJECTOR`) and
:class:`~torchrl_r2.objectives.InfoNCEWorldModelLoss` built from
:class:`~torchrl_r2.objectives.InfoNCEConfig` (``R2DreamerConfig.infonce``, Hydra
``model.infonce.*``).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from tensordict.nn import TensorDictSequential
from torchrl.objectives import LossModule

from torchrl_r2.loss_settings import WorldModelWeights
from torchrl_r2.methods.r2dreamer import PROJECTOR
from torchrl_r2.methods.registry import RepresentationMethod, register_method
from torchrl_r2.objectives.infonce import InfoNCEConfig, InfoNCEWorldModelLoss

if TYPE_CHECKING:
    from torchrl_r2.modules.world_model import DreamerNets

__all__ = ["INFONCE"]


def _info_nce(
    world_model: TensorDictSequential, nets: DreamerNets, settings: InfoNCEConfig, weights: WorldModelWeights
) -> LossModule:
    return InfoNCEWorldModelLoss(world_model, settings=settings, weights=weights)


#: The method's registry entry.
INFONCE = register_method(
    RepresentationMethod("infonce", "Dreamer-InfoNCE", _info_nce, heads=(PROJECTOR,), settings=InfoNCEConfig)
)
