"""Dreamer: the decoder baseline, reconstruction in place of Barlow Twins.

The method ``model/method=dreamer``: a :data:`DECODER` network (the authors' CNN
decoder, an MLP for vector observations) written to ``("next", "reco_pixels")``, and
:class:`~torchrl_r2.objectives.ReconstructionWorldModelLoss` built from
:class:`~torchrl_r2.settings.ReconstructionSettings`.
"""

from __future__ import annotations

from tensordict.nn import TensorDictSequential
from torch import nn
from torchrl.modules import DreamerV3MLP
from torchrl.objectives import LossModule

from torchrl_r2.methods.registry import MethodNetwork, NetworkSizes, RepresentationMethod, register_method
from torchrl_r2.modules.decoder import ReferenceImageDecoder
from torchrl_r2.objectives.reconstruction import ReconstructionWorldModelLoss
from torchrl_r2.settings import ReconstructionSettings, WorldModelWeights

__all__ = ["DECODER", "DREAMER"]


def _decoder(sizes: NetworkSizes, settings: ReconstructionSettings) -> nn.Module:
    if not sizes.from_pixels:
        return DreamerV3MLP(
            sizes.feature_dim, sizes.observation_shape[0], depth=sizes.mlp_layers, num_cells=sizes.units
        )
    return ReferenceImageDecoder(
        sizes.state_dim,
        sizes.belief_dim,
        image_shape=sizes.observation_shape,
        depth=sizes.cnn_depth,
        mults=sizes.cnn_mults,
        kernel_size=sizes.cnn_kernel,
        units=sizes.units,
        num_blocks=sizes.blocks,
    )


def _reconstruction(
    world_model: TensorDictSequential, nets: nn.Module, settings: ReconstructionSettings, weights: WorldModelWeights
) -> LossModule:
    # The reference's Dreamer: images compared in [0, 1] (no symlog), vectors with symlog(x).
    return ReconstructionWorldModelLoss(
        world_model, settings=settings, symlog_target=not nets.from_pixels, weights=weights
    )


#: The authors' CNN decoder (an MLP for vectors), written to ``("next", "reco_pixels")``.
DECODER = MethodNetwork("decoder", _decoder, out_key=("next", "reco_pixels"))

#: The method's registry entry.
DREAMER = register_method(RepresentationMethod(ReconstructionSettings, "Dreamer", _reconstruction, (DECODER,)))
