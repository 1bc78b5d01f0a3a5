"""torchrl-r2: R2-Dreamer (decoder-free DreamerV3 with a Barlow Twins world-model loss) for TorchRL.

The top level holds the assembly: :class:`R2DreamerConfig` (paper defaults and
sizes), :func:`make_agent` (the whole learner), :func:`make_world_model` and
:func:`make_sample` (a synthetic replay batch), and the registry of
representation methods (:func:`register_method`, :func:`get_method`:
:mod:`torchrl_r2.registry`; the built-in ones are in :mod:`torchrl_r2.methods`).
Losses are in :mod:`torchrl_r2.objectives`, networks in :mod:`torchrl_r2.modules`,
environments in :mod:`torchrl_r2.envs`.
"""
from __future__ import annotations

from torchrl_r2.agent import MODEL_LOSSES, MODEL_UPDATERS, R2DreamerAgent, make_agent, make_model_loss
from torchrl_r2.config import MODEL_SIZES, REP_LOSSES, ModelSize, R2DreamerConfig
from torchrl_r2.modules.world_model import DreamerNets, make_world_model
from torchrl_r2.registry import RepresentationMethod, get_method, register_method
from torchrl_r2.sample import make_sample

__version__ = "0.1.0.dev0"

__all__ = [
    "MODEL_LOSSES",
    "MODEL_SIZES",
    "MODEL_UPDATERS",
    "REP_LOSSES",
    "DreamerNets",
    "ModelSize",
    "R2DreamerAgent",
    "R2DreamerConfig",
    "RepresentationMethod",
    "get_method",
    "make_agent",
    "make_model_loss",
    "make_sample",
    "make_world_model",
    "register_method",
]
