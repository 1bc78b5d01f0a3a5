"""R2-Dreamer: Barlow Twins between the image embedding and a projection of the RSSM state.

The method ``model/method=r2dreamer`` (the default): a :data:`PROJECTOR` network
``k_t = W [z_t; h_t]`` written to ``("next", "projection")``, and
:class:`~torchrl_r2.objectives.BarlowTwinsWorldModelLoss` built from its settings,
:class:`~torchrl_r2.settings.BarlowTwinsSettings`.
"""

from __future__ import annotations

from tensordict.nn import TensorDictSequential
from torch import nn
from torchrl.objectives import LossModule

from torchrl_r2.methods.registry import MethodNetwork, NetworkSizes, RepresentationMethod, register_method
from torchrl_r2.modules.projector import Projector
from torchrl_r2.objectives.barlow_twins import BarlowTwinsWorldModelLoss
from torchrl_r2.settings import BarlowTwinsSettings, WorldModelWeights

__all__ = ["PROJECTOR", "R2DREAMER"]


def _projector(sizes: NetworkSizes, settings: BarlowTwinsSettings) -> nn.Module:
    return Projector(sizes.state_dim, sizes.belief_dim, sizes.embed_dim)


def _barlow_twins(
    world_model: TensorDictSequential, nets: nn.Module, settings: BarlowTwinsSettings, weights: WorldModelWeights
) -> LossModule:
    return BarlowTwinsWorldModelLoss(world_model, settings=settings, weights=weights)


#: ``k_t = W [z_t; h_t]``, written to ``("next", "projection")`` (R2-Dreamer, InfoNCE).
PROJECTOR = MethodNetwork("projector", _projector, out_key=("next", "projection"))

#: The method's registry entry.
R2DREAMER = register_method(RepresentationMethod(BarlowTwinsSettings, "R2-Dreamer", _barlow_twins, (PROJECTOR,)))
