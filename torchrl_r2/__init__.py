"""torchrl-r2: R2-Dreamer (decoder-free DreamerV3 with a Barlow Twins world-model loss) for TorchRL.

The top level holds the assembly: :class:`R2DreamerConfig` (paper defaults and
sizes; ``method`` selects the representation method, :mod:`torchrl_r2.methods`),
:class:`DreamerNets` (every network), :func:`make_agent` (the whole learner),
:func:`make_world_model` and :func:`make_sample` (a synthetic replay batch). Settings
are in :mod:`torchrl_r2.settings`, losses in :mod:`torchrl_r2.objectives`, networks in
:mod:`torchrl_r2.modules`, environments in :mod:`torchrl_r2.envs`, the training run in
:mod:`torchrl_r2.training`.
"""

from __future__ import annotations

from torchrl_r2.agent import R2DreamerAgent, make_agent, make_model_loss
from torchrl_r2.config import MODEL_SIZES, ModelSize, R2DreamerConfig
from torchrl_r2.methods import RepresentationMethod, get_method, method_names, register_method
from torchrl_r2.nets import DreamerNets, make_world_model
from torchrl_r2.sample import make_sample

__version__ = "0.1.0"

__all__ = [
    "MODEL_SIZES",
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
    "method_names",
    "register_method",
]
