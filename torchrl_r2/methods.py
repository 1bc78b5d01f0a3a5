"""The five built-in representation methods, one :class:`~torchrl_r2.registry.RepresentationMethod` each.

Everything that differs between R2-Dreamer and its baselines is in its entry
below: the world-model loss and how the config feeds it, the extra networks
(projector, decoder or prototype heads), the nested settings of
:class:`~torchrl_r2.R2DreamerConfig`, DreamerPro's per-update EMA step and the
pixels-only / augments-itself flags. Importing the package registers them.

========================  ================  =====================  ==================
``rep_loss``              heads             settings               updater
========================  ================  =====================  ==================
``"r2dreamer"``           projector         ``barlow_twins``
``"dreamer"``             decoder           ``reconstruction``
``"infonce"``             projector         ``infonce``
``"dreamerpro"``          prototype heads   ``dreamer_pro``        EMA target encoder
``"none"``
========================  ================  =====================  ==================
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from tensordict.nn import TensorDictSequential
from torch import nn
from torchrl.modules import DreamerV3MLP
from torchrl.objectives import LossModule
from torchrl.objectives.utils import TargetNetUpdater

from torchrl_r2.modules.decoder import ReferenceImageDecoder
from torchrl_r2.modules.projector import Projector
from torchrl_r2.modules.prototypes import PrototypeHeads
from torchrl_r2.objectives.dreamer_pro import DreamerProUpdater, DreamerProWorldModelLoss
from torchrl_r2.objectives.infonce import InfoNCEWorldModelLoss
from torchrl_r2.objectives.reconstruction import ReconstructionWorldModelLoss
from torchrl_r2.objectives.world_model import BarlowTwinsWorldModelLoss
from torchrl_r2.registry import Head, RepresentationMethod, register_method

if TYPE_CHECKING:
    from torchrl_r2.config import R2DreamerConfig
    from torchrl_r2.modules.world_model import DreamerNets

__all__ = ["DECODER", "PROJECTOR", "PROTOTYPE_HEADS"]


def _projector(nets: DreamerNets) -> nn.Module:
    return Projector(nets.state_dim, nets.belief_dim, nets.embed_dim)


def _decoder(nets: DreamerNets) -> nn.Module:
    config, size = nets.config, nets.config.model
    if not nets.from_pixels:
        features = nets.state_dim + nets.belief_dim
        return DreamerV3MLP(features, nets.observation_shape[0], depth=config.mlp_layers, num_cells=size.units)
    return ReferenceImageDecoder(
        nets.state_dim,
        nets.belief_dim,
        image_shape=nets.observation_shape,
        depth=size.cnn_depth,
        mults=config.cnn_mults,
        kernel_size=config.cnn_kernel,
        units=size.units,
        num_blocks=size.blocks,
    )


def _prototype_heads(nets: DreamerNets) -> nn.Module:
    settings = nets.config.dreamer_pro
    return PrototypeHeads(
        nets.embed_dim,
        nets.state_dim + nets.belief_dim,
        num_prototypes=settings.num_prototypes,
        prototype_dim=settings.prototype_dim,
    )


#: ``k_t = W [z_t; h_t]``, written to ``("next", "projection")`` (R2-Dreamer, InfoNCE).
PROJECTOR = Head("projector", _projector, out_key=("next", "projection"))
#: The authors' CNN decoder (an MLP for vectors), written to ``("next", "reco_pixels")`` (Dreamer).
DECODER = Head("decoder", _decoder, out_key=("next", "reco_pixels"))
#: DreamerPro's prototypes and projections; the loss calls them, outside the world model.
PROTOTYPE_HEADS = Head("prototype_heads", _prototype_heads)


def _barlow_twins(
    config: R2DreamerConfig, world_model: TensorDictSequential, nets: DreamerNets
) -> LossModule:
    settings = config.barlow_twins
    return BarlowTwinsWorldModelLoss(
        world_model,
        lambda_barlow=settings.lambda_barlow,
        redundancy_weight=settings.redundancy_weight,
        eps=settings.eps,
        weights=config.world_model_weights,
    )


def _no_representation(
    config: R2DreamerConfig, world_model: TensorDictSequential, nets: DreamerNets
) -> LossModule:
    return BarlowTwinsWorldModelLoss(world_model, lambda_barlow=0.0, weights=config.world_model_weights)


def _reconstruction(
    config: R2DreamerConfig, world_model: TensorDictSequential, nets: DreamerNets
) -> LossModule:
    # The reference's Dreamer: images compared in [0, 1] (no symlog), vectors with symlog(x).
    return ReconstructionWorldModelLoss(
        world_model,
        lambda_reconstruction=config.reconstruction.lambda_reconstruction,
        symlog_target=not nets.from_pixels,
        weights=config.world_model_weights,
    )


def _info_nce(
    config: R2DreamerConfig, world_model: TensorDictSequential, nets: DreamerNets
) -> LossModule:
    return InfoNCEWorldModelLoss(
        world_model, lambda_infonce=config.infonce.lambda_infonce, weights=config.world_model_weights
    )


def _prototypes(
    config: R2DreamerConfig, world_model: TensorDictSequential, nets: DreamerNets
) -> LossModule:
    settings = config.dreamer_pro
    return DreamerProWorldModelLoss(
        world_model,
        nets.encoder,
        nets.prototype_heads,
        lambda_swav=settings.lambda_swav,
        lambda_temporal=settings.lambda_temporal,
        lambda_norm=settings.lambda_norm,
        temperature=settings.temperature,
        sinkhorn_eps=settings.sinkhorn_eps,
        sinkhorn_iterations=settings.sinkhorn_iterations,
        freeze_prototypes_updates=settings.freeze_prototypes_updates,
        shift=settings.shift,
        warm_up=settings.warm_up,
        weights=config.world_model_weights,
    )


def _prototype_updater(config: R2DreamerConfig, loss: LossModule) -> TargetNetUpdater:
    return DreamerProUpdater(loss, tau=config.dreamer_pro.target_encoder_tau)


register_method(
    RepresentationMethod(
        "r2dreamer", "R2-Dreamer", _barlow_twins, heads=(PROJECTOR,), settings="barlow_twins"
    )
)
register_method(
    RepresentationMethod("dreamer", "Dreamer", _reconstruction, heads=(DECODER,), settings="reconstruction")
)
register_method(
    RepresentationMethod("infonce", "Dreamer-InfoNCE", _info_nce, heads=(PROJECTOR,), settings="infonce")
)
register_method(
    RepresentationMethod(
        "dreamerpro",
        "DreamerPro",
        _prototypes,
        heads=(PROTOTYPE_HEADS,),
        settings="dreamer_pro",
        build_updater=_prototype_updater,
        pixels_only=True,
        augments_itself=True,  # two randomly shifted views of each sequence (dreamer_pro.shift)
    )
)
register_method(RepresentationMethod("none", "Dreamer without decoder", _no_representation))
