"""The trainable parts of the DreamerPro baseline: prototypes and two projections.

DreamerPro (Deng et al., 2022) clusters augmented image embeddings on learned
prototypes (SwAV) and asks the latent state to predict the cluster of its frame.
The authors' R2-Dreamer code re-implements it on DreamerV3 with 2500 prototypes
of dimension 32 (``model.dreamer_pro`` in its ``configs/model/_base_.yaml``).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["PrototypeHeads"]


class PrototypeHeads(nn.Module):
    """Prototypes ``[P, L]`` and the projections of embeddings and latent states onto them.

    ``observation_projection`` maps an image embedding ``e_t`` (``[..., E]``) and
    ``feature_projection`` an RSSM feature ``[z_t; h_t]`` (``[..., F]``) to the
    prototype space ``[..., L]``; :class:`~torchrl_r2.objectives.DreamerProWorldModelLoss`
    L2-normalises both and scores them against the L2-normalised prototypes. As in
    the authors' code the projections are ``nn.Linear`` layers with a bias and
    PyTorch's default initialisation, and the prototypes start as normalised
    Gaussian vectors; :meth:`normalize_prototypes_` puts them back on the unit
    sphere after each optimiser step.

    Args:
        embed_dim (int): Embedding size ``E``.
        feature_dim (int): RSSM feature size ``F = S*K + D``.
        num_prototypes (int): ``P`` (DreamerPro's ``num_prototypes`` setting).
        prototype_dim (int): ``L`` (its ``prototype_dim``).
        device (torch.device, optional): Device of the parameters.

    At the "12M" size (``E = 1024``, ``F = 2560``) with DreamerPro's sizes it holds 194,752 parameters:
    80,000 prototype entries, 32,800 and 81,952 in the two projections.

    Examples:
        >>> import torch
        >>> from torchrl_r2.modules import PrototypeHeads
        >>> heads = PrototypeHeads(embed_dim=8, feature_dim=12, num_prototypes=5, prototype_dim=4)
        >>> heads.prototypes.shape, heads.observation_projection(torch.zeros(2, 3, 8)).shape
        (torch.Size([5, 4]), torch.Size([2, 3, 4]))
    """

    def __init__(
        self,
        embed_dim: int,
        feature_dim: int,
        *,
        num_prototypes: int,
        prototype_dim: int,
        device: torch.device | str | None = None,
    ):
        super().__init__()
        for name, value in (
            ("embed_dim", embed_dim),
            ("feature_dim", feature_dim),
            ("num_prototypes", num_prototypes),
            ("prototype_dim", prototype_dim),
        ):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"PrototypeHeads: {name} must be a positive int, got {value!r}.")
        # (P, L) unit vectors
        self.prototypes = nn.Parameter(F.normalize(torch.randn(num_prototypes, prototype_dim, device=device), dim=-1))
        self.observation_projection = nn.Linear(embed_dim, prototype_dim, device=device)
        self.feature_projection = nn.Linear(feature_dim, prototype_dim, device=device)

    @torch.no_grad()
    def normalize_prototypes_(self) -> None:
        """Rescale every prototype to unit L2 norm, in place."""
        self.prototypes.copy_(F.normalize(self.prototypes, dim=-1))
