"""DreamerPro: SwAV prototypes on two shifted views, a temporal term and an EMA target encoder.

The method registered as ``rep_loss="dreamerpro"``: the :data:`PROTOTYPE_HEADS`
(prototypes and two projections, called by the loss, outside the world model),
:class:`~torchrl_r2.objectives.DreamerProWorldModelLoss` and its per-update
:class:`~torchrl_r2.objectives.DreamerProUpdater`, all built from
:class:`~torchrl_r2.objectives.DreamerProConfig` (``R2DreamerConfig.dreamer_pro``,
Hydra ``model.dreamer_pro.*``). Pixels only; it augments its own inputs.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from tensordict.nn import TensorDictSequential
from torch import nn
from torchrl.objectives import LossModule
from torchrl.objectives.utils import TargetNetUpdater

from torchrl_r2.loss_settings import WorldModelWeights
from torchrl_r2.methods.registry import Head, RepresentationMethod, register_method
from torchrl_r2.modules.prototypes import PrototypeHeads
from torchrl_r2.objectives.dreamer_pro import DreamerProConfig, DreamerProUpdater, DreamerProWorldModelLoss

if TYPE_CHECKING:
    from torchrl_r2.modules.world_model import DreamerNets

__all__ = ["DREAMERPRO", "PROTOTYPE_HEADS"]


def _prototype_heads(nets: DreamerNets, settings: DreamerProConfig) -> nn.Module:
    return PrototypeHeads(
        nets.embed_dim,
        nets.state_dim + nets.belief_dim,
        num_prototypes=settings.num_prototypes,
        prototype_dim=settings.prototype_dim,
    )


def _prototypes(
    world_model: TensorDictSequential, nets: DreamerNets, settings: DreamerProConfig, weights: WorldModelWeights
) -> LossModule:
    return DreamerProWorldModelLoss(world_model, nets.encoder, nets.prototype_heads, settings=settings, weights=weights)


def _prototype_updater(loss: LossModule, settings: DreamerProConfig) -> TargetNetUpdater:
    return DreamerProUpdater(loss, tau=settings.target_encoder_tau)


#: DreamerPro's prototypes and projections; the loss calls them, outside the world model.
PROTOTYPE_HEADS = Head("prototype_heads", _prototype_heads)

#: The method's registry entry.
DREAMERPRO = register_method(
    RepresentationMethod(
        "dreamerpro",
        "DreamerPro",
        _prototypes,
        heads=(PROTOTYPE_HEADS,),
        settings=DreamerProConfig,
        settings_name="dreamer_pro",
        build_updater=_prototype_updater,
        pixels_only=True,
        augments_itself=True,  # two randomly shifted views of each sequence (dreamer_pro.shift)
    )
)
