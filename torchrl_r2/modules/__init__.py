"""Networks for R2-Dreamer and its baselines (TensorDict-compatible ``nn.Module`` s)."""

from __future__ import annotations

from torchrl_r2.modules.action_space import ActionSpace
from torchrl_r2.modules.actor import DreamerV3ContinuousActor, DreamerV3OneHotActor
from torchrl_r2.modules.decoder import ReferenceImageDecoder
from torchrl_r2.modules.encoder import ReferenceImageEncoder
from torchrl_r2.modules.projector import Projector
from torchrl_r2.modules.proprio_encoder import ProprioEncoder
from torchrl_r2.modules.prototypes import PrototypeHeads
from torchrl_r2.modules.rssm import R2RSSMPosterior, R2RSSMPrior, R2RSSMRollout
from torchrl_r2.modules.stride_encoder import StrideTwoImageEncoder

__all__: list[str] = [
    "ActionSpace",
    "DreamerV3ContinuousActor",
    "DreamerV3OneHotActor",
    "Projector",
    "PrototypeHeads",
    "ProprioEncoder",
    "R2RSSMPosterior",
    "R2RSSMPrior",
    "R2RSSMRollout",
    "ReferenceImageDecoder",
    "ReferenceImageEncoder",
    "StrideTwoImageEncoder",
]
