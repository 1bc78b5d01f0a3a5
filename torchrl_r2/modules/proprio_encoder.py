"""MLP encoder for vector (proprioceptive) observations."""

from __future__ import annotations

import torch
from torch import nn
from torchrl.modules import DreamerV3MLP
from torchrl.modules.functional import symlog

__all__ = ["ProprioEncoder"]


class ProprioEncoder(nn.Module):
    """Symlog input followed by ``depth`` x [Linear, RMSNorm, SiLU] (DreamerV3 MLP encoder).

    Args:
        observation_dim (int): Size of the observation vector.
        units (int, optional): Hidden and output width. Defaults to ``256``.
        depth (int, optional): Hidden layers. Defaults to ``3``.
        device (torch.device, optional): Device of the parameters.

    The input is ``[*batch, observation_dim]`` (any float dtype), the output
    ``[*batch, units]``.

    Examples:
        >>> import torch
        >>> from torchrl_r2.modules import ProprioEncoder
        >>> ProprioEncoder(5, units=8)(torch.randn(2, 3, 5)).shape
        torch.Size([2, 3, 8])
    """

    def __init__(
        self,
        observation_dim: int,
        units: int = 256,
        depth: int = 3,
        *,
        device: torch.device | str | None = None,
    ):
        super().__init__()
        if observation_dim < 1 or units < 1 or depth < 1:
            raise ValueError(
                "ProprioEncoder needs positive observation_dim, units and depth; got "
                f"{observation_dim}, {units}, {depth}."
            )
        self.observation_dim = observation_dim
        self.units = units
        self.mlp = DreamerV3MLP(observation_dim, None, depth=depth, num_cells=units, device=device)

    def output_features(self) -> int:
        """Size ``E`` of the embedding."""
        return self.units

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        if observation.shape[-1] != self.observation_dim:
            raise ValueError(
                f"ProprioEncoder expects observations [..., {self.observation_dim}]; got {tuple(observation.shape)}."
            )
        # (*batch, O) -> (*batch, U)
        return self.mlp(symlog(observation.float()))
