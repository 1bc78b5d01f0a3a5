"""Losses: Barlow Twins and the DreamerV3 world-model losses of R2-Dreamer and its baselines.

Each world-model loss of a representation method sits in its own module and takes its
method's settings (:mod:`torchrl_r2.settings`) as ``settings=`` and the shared weights
(:class:`~torchrl_r2.settings.WorldModelWeights`) as ``weights=``; the methods that
build them are :mod:`torchrl_r2.methods`.
"""

from __future__ import annotations

from torchrl_r2.objectives.barlow_twins import BarlowTwinsLoss, BarlowTwinsWorldModelLoss
from torchrl_r2.objectives.decoder_free import DecoderFreeWorldModelLoss
from torchrl_r2.objectives.dreamer_pro import DreamerProUpdater, DreamerProWorldModelLoss
from torchrl_r2.objectives.functional import barlow_twins_loss, info_nce_loss
from torchrl_r2.objectives.imagination import ImaginationActorLoss
from torchrl_r2.objectives.infonce import InfoNCEWorldModelLoss
from torchrl_r2.objectives.reconstruction import ReconstructionWorldModelLoss

__all__ = [
    "BarlowTwinsLoss",
    "BarlowTwinsWorldModelLoss",
    "DecoderFreeWorldModelLoss",
    "DreamerProUpdater",
    "DreamerProWorldModelLoss",
    "ImaginationActorLoss",
    "InfoNCEWorldModelLoss",
    "ReconstructionWorldModelLoss",
    "barlow_twins_loss",
    "info_nce_loss",
]
