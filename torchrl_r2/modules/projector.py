"""The R2-Dreamer projector ``k_t = W [z_t; h_t]`` (``eq:rssm_models``)."""

from __future__ import annotations

import torch
from torch import nn

from torchrl_r2.modules.encoder import dreamer_init_

__all__ = ["Projector"]


class Projector(nn.Module):
    """Linear map from the RSSM state ``[state, belief]`` to the embedding size.

    The only module R2-Dreamer adds to DreamerV3: a bias-free linear layer whose
    output ``k_t`` is correlated with the image embedding ``e_t`` by the Barlow
    Twins loss. Weights use the DreamerV3 truncated-normal initialisation
    (std ``1.1368 / sqrt(fan_in)``, clipped at two std), like every other layer.

    Args:
        state_dim (int): Flat stochastic state size ``S*K``.
        belief_dim (int): Deterministic state size ``D``.
        embed_dim (int): Embedding size ``E`` of the image encoder.
        bias (bool, optional): Add a bias. Defaults to ``False`` (reference).
        device (torch.device, optional): Device of the parameters.

    Inputs are ``state`` ``[*batch, S*K]`` and ``belief`` ``[*batch, D]``,
    concatenated in that order (``F = S*K + D``); the output is ``[*batch, E]``.
    At the "12M" size (``F = 2560``, ``E = 1024``) it holds 2,621,440 parameters.

    Examples:
        >>> import torch
        >>> from torchrl_r2.modules import Projector
        >>> projector = Projector(state_dim=16, belief_dim=32, embed_dim=8)
        >>> projector(torch.zeros(4, 5, 16), torch.randn(4, 5, 32)).shape
        torch.Size([4, 5, 8])
    """

    def __init__(
        self,
        state_dim: int,
        belief_dim: int,
        embed_dim: int,
        *,
        bias: bool = False,
        device: torch.device | str | None = None,
    ):
        super().__init__()
        for name, value in (("state_dim", state_dim), ("belief_dim", belief_dim), ("embed_dim", embed_dim)):
            if value < 1:
                raise ValueError(f"Projector: {name} must be a positive integer, got {value}.")
        self.state_dim = state_dim
        self.belief_dim = belief_dim
        self.linear = nn.Linear(state_dim + belief_dim, embed_dim, bias=bias, device=device)
        dreamer_init_(self.linear)

    def forward(self, state: torch.Tensor, belief: torch.Tensor) -> torch.Tensor:
        if state.shape[-1] != self.state_dim or belief.shape[-1] != self.belief_dim:
            raise ValueError(
                f"Projector expects state [..., {self.state_dim}] and belief [..., "
                f"{self.belief_dim}]; got {tuple(state.shape)} and {tuple(belief.shape)}."
            )
        # (*batch, F) -> (*batch, E)
        return self.linear(torch.cat([state, belief], -1))
