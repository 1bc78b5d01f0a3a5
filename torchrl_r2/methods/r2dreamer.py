"""R2-Dreamer: Barlow Twins between the image embedding and a projection of the RSSM state.

The method registered as ``rep_loss="r2dreamer"``: a :data:`PROJECTOR` head
``k_t = W [z_t; h_t]`` written to ``("next", "projection")``, and
:class:`~torchrl_r2.objectives.BarlowTwinsWorldModelLoss` built from its settings,
:class:`~torchrl_r2.objectives.BarlowTwinsConfig` (``R2DreamerConfig.barlow_twins``,
Hydra ``model.barlow_twins.*``).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from tensordict.nn import TensorDictSequential
from torch import nn
from torchrl.objectives import LossModule

from torchrl_r2.loss_settings import WorldModelWeights
from torchrl_r2.methods.registry import Head, RepresentationMethod, register_method
from torchrl_r2.modules.projector import Projector
from torchrl_r2.objectives.world_model import BarlowTwinsConfig, BarlowTwinsWorldModelLoss

if TYPE_CHECKING:
    from torchrl_r2.modules.world_model import DreamerNets

__all__ = ["PROJECTOR", "R2DREAMER"]


def _projector(nets: DreamerNets, settings: BarlowTwinsConfig | None) -> nn.Module:
    return Projector(nets.state_dim, nets.belief_dim, nets.embed_dim)


def _barlow_twins(
    world_model: TensorDictSequential, nets: DreamerNets, settings: BarlowTwinsConfig, weights: WorldModelWeights
) -> LossModule:
    return BarlowTwinsWorldModelLoss(world_model, settings=settings, weights=weights)


#: ``k_t = W [z_t; h_t]``, written to ``("next", "projection")`` (R2-Dreamer, InfoNCE).
PROJECTOR = Head("projector", _projector, out_key=("next", "projection"))

#: The method's registry entry.
R2DREAMER = register_method(
    RepresentationMethod(
        "r2dreamer", "R2-Dreamer", _barlow_twins, heads=(PROJECTOR,), settings=BarlowTwinsConfig,
        settings_name="barlow_twins",
    )
)
