"""Dreamer: the decoder baseline, reconstruction in place of Barlow Twins.

The method registered as ``rep_loss="dreamer"``: a :data:`DECODER` head (the
authors' CNN decoder, an MLP for vector observations) written to ``("next",
"reco_pixels")``, and :class:`~torchrl_r2.objectives.ReconstructionWorldModelLoss`
built from :class:`~torchrl_r2.objectives.ReconstructionConfig`
(``R2DreamerConfig.reconstruction``, Hydra ``model.reconstruction.*``).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from tensordict.nn import TensorDictSequential
from torch import nn
from torchrl.modules import DreamerV3MLP
from torchrl.objectives import LossModule

from torchrl_r2.loss_settings import WorldModelWeights
from torchrl_r2.methods.registry import Head, RepresentationMethod, register_method
from torchrl_r2.modules.decoder import ReferenceImageDecoder
from torchrl_r2.objectives.reconstruction import ReconstructionConfig, ReconstructionWorldModelLoss

if TYPE_CHECKING:
    from torchrl_r2.modules.world_model import DreamerNets

__all__ = ["DECODER", "DREAMER"]


def _decoder(nets: DreamerNets, settings: ReconstructionConfig) -> nn.Module:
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


def _reconstruction(
    world_model: TensorDictSequential, nets: DreamerNets, settings: ReconstructionConfig, weights: WorldModelWeights
) -> LossModule:
    # The reference's Dreamer: images compared in [0, 1] (no symlog), vectors with symlog(x).
    return ReconstructionWorldModelLoss(
        world_model, settings=settings, symlog_target=not nets.from_pixels, weights=weights
    )


#: The authors' CNN decoder (an MLP for vectors), written to ``("next", "reco_pixels")``.
DECODER = Head("decoder", _decoder, out_key=("next", "reco_pixels"))

#: The method's registry entry.
DREAMER = register_method(
    RepresentationMethod(
        "dreamer", "Dreamer", _reconstruction, heads=(DECODER,), settings=ReconstructionConfig,
        settings_name="reconstruction",
    )
)
