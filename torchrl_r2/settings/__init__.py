"""Settings of the learner's losses: the loss weights and each built-in method's settings.

- :class:`MethodSettings`, the base of every method's settings (``model.method``);
- the built-in methods' settings, one module each, named as the methods' own modules in
  :mod:`torchrl_r2.methods`: :class:`BarlowTwinsSettings` (``"r2dreamer"``),
  :class:`ReconstructionSettings` (``"dreamer"``), :class:`InfoNCESettings`,
  :class:`DreamerProSettings` and :class:`NoRepresentationSettings` (``"none"``);
- :class:`LossWeights` (``model.loss_weights``) and :class:`WorldModelWeights` (what the
  world-model losses take), with :func:`check_loss_weights`.

Every default of these settings is written here, once: the losses, the networks and the
pure functions of :mod:`torchrl_r2.objectives.functional` read it. This package imports
only :mod:`torchrl_r2.validation`, so every layer above can build on it.
"""

from __future__ import annotations

from torchrl_r2.settings.dreamer import ReconstructionSettings
from torchrl_r2.settings.dreamerpro import DreamerProSettings
from torchrl_r2.settings.infonce import InfoNCESettings
from torchrl_r2.settings.method import MethodSettings
from torchrl_r2.settings.none import NoRepresentationSettings
from torchrl_r2.settings.r2dreamer import BarlowTwinsSettings
from torchrl_r2.settings.weights import LossWeights, WorldModelWeights, check_loss_weights

__all__ = [
    "BarlowTwinsSettings",
    "DreamerProSettings",
    "InfoNCESettings",
    "LossWeights",
    "MethodSettings",
    "NoRepresentationSettings",
    "ReconstructionSettings",
    "WorldModelWeights",
    "check_loss_weights",
]
