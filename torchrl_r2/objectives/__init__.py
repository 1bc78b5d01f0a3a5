"""Losses: Barlow Twins and the DreamerV3 world-model losses of R2-Dreamer and its baselines."""
from __future__ import annotations

from torchrl_r2.objectives.barlow_twins import BarlowTwinsLoss
from torchrl_r2.objectives.dreamer_pro import DreamerProUpdater, DreamerProWorldModelLoss
from torchrl_r2.objectives.functional import barlow_twins_loss, info_nce_loss
from torchrl_r2.objectives.imagination import ImaginationActorLoss
from torchrl_r2.objectives.infonce import InfoNCEWorldModelLoss
from torchrl_r2.objectives.reconstruction import ReconstructionWorldModelLoss
from torchrl_r2.objectives.weights import WorldModelWeights
from torchrl_r2.objectives.world_model import BarlowTwinsWorldModelLoss, DecoderFreeWorldModelLoss

__all__ = [
    "BarlowTwinsLoss",
    "BarlowTwinsWorldModelLoss",
    "DecoderFreeWorldModelLoss",
    "DreamerProUpdater",
    "DreamerProWorldModelLoss",
    "ImaginationActorLoss",
    "InfoNCEWorldModelLoss",
    "ReconstructionWorldModelLoss",
    "WorldModelWeights",
    "barlow_twins_loss",
    "info_nce_loss",
]
