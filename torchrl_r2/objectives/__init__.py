"""Losses: Barlow Twins and the DreamerV3 world-model losses of R2-Dreamer and its baselines.

Each world-model loss of a representation method sits in its own module with the
dataclass of its settings (``BarlowTwinsConfig`` next to ``BarlowTwinsWorldModelLoss``,
...); the methods that use them are :mod:`torchrl_r2.methods`.
"""
from __future__ import annotations

from torchrl_r2.objectives.barlow_twins import BarlowTwinsLoss
from torchrl_r2.objectives.decoder_free import DecoderFreeWorldModelLoss
from torchrl_r2.objectives.dreamer_pro import DreamerProConfig, DreamerProUpdater, DreamerProWorldModelLoss
from torchrl_r2.objectives.functional import barlow_twins_loss, info_nce_loss
from torchrl_r2.objectives.imagination import ImaginationActorLoss
from torchrl_r2.objectives.infonce import InfoNCEConfig, InfoNCEWorldModelLoss
from torchrl_r2.objectives.reconstruction import ReconstructionConfig, ReconstructionWorldModelLoss
from torchrl_r2.objectives.weights import WorldModelWeights
from torchrl_r2.objectives.world_model import BarlowTwinsConfig, BarlowTwinsWorldModelLoss

__all__ = [
    "BarlowTwinsConfig",
    "BarlowTwinsLoss",
    "BarlowTwinsWorldModelLoss",
    "DecoderFreeWorldModelLoss",
    "DreamerProConfig",
    "DreamerProUpdater",
    "DreamerProWorldModelLoss",
    "ImaginationActorLoss",
    "InfoNCEConfig",
    "InfoNCEWorldModelLoss",
    "ReconstructionConfig",
    "ReconstructionWorldModelLoss",
    "WorldModelWeights",
    "barlow_twins_loss",
    "info_nce_loss",
]
