"""DreamerPro: SwAV prototypes on two shifted views, a temporal term and an EMA target encoder.

The method ``model/method=dreamerpro``: the :data:`PROTOTYPE_HEADS` (prototypes and
two projections, called by the loss, outside the world model),
:class:`~torchrl_r2.objectives.DreamerProWorldModelLoss` and its per-update
:class:`~torchrl_r2.objectives.DreamerProUpdater`, all built from
:class:`~torchrl_r2.settings.DreamerProSettings`. Pixels only; it augments its own inputs.
"""

from __future__ import annotations

from tensordict.nn import TensorDictSequential
from torch import nn
from torchrl.objectives import LossModule
from torchrl.objectives.utils import TargetNetUpdater

from torchrl_r2.methods.registry import MethodNetwork, NetworkSizes, RepresentationMethod, register_method
from torchrl_r2.modules.prototypes import PrototypeHeads
from torchrl_r2.objectives.dreamer_pro import DreamerProUpdater, DreamerProWorldModelLoss
from torchrl_r2.settings import DreamerProSettings, WorldModelWeights

__all__ = ["DREAMERPRO", "PROTOTYPE_HEADS"]


def _prototype_heads(sizes: NetworkSizes, settings: DreamerProSettings) -> nn.Module:
    return PrototypeHeads(
        sizes.embed_dim, sizes.feature_dim, num_prototypes=settings.num_prototypes, prototype_dim=settings.prototype_dim
    )


def _prototypes(
    world_model: TensorDictSequential, nets: nn.Module, settings: DreamerProSettings, weights: WorldModelWeights
) -> LossModule:
    return DreamerProWorldModelLoss(world_model, nets.encoder, nets.prototype_heads, settings=settings, weights=weights)


def _prototype_updater(loss: LossModule, settings: DreamerProSettings) -> TargetNetUpdater:
    return DreamerProUpdater(loss, tau=settings.target_encoder_tau)


#: DreamerPro's prototypes and projections; the loss calls them, outside the world model.
PROTOTYPE_HEADS = MethodNetwork("prototype_heads", _prototype_heads)

#: The method's registry entry.
DREAMERPRO = register_method(
    RepresentationMethod(
        DreamerProSettings,
        "DreamerPro",
        _prototypes,
        (PROTOTYPE_HEADS,),
        build_updater=_prototype_updater,
        pixels_only=True,
        augments_itself=True,  # two randomly shifted views of each sequence (model.method.shift)
    )
)
