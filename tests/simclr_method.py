"""A representation method from outside the package, as a user writes it: this module registers it on import.

The toy is SimCLR-style: the NT-Xent (normalised temperature-scaled cross-entropy) between the
projection of the RSSM state and the detached image embedding, with its weight and a temperature.
``tests/test_toy_method.py`` names this module in ``model.method_modules``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from torchrl_r2 import RepresentationMethod, register_method
from torchrl_r2.methods import MethodNetwork
from torchrl_r2.objectives import DecoderFreeWorldModelLoss
from torchrl_r2.objectives.weights import register_coefficients
from torchrl_r2.settings import MethodSettings


@dataclass
class SimCLRSettings(MethodSettings):
    """The toy's settings (Hydra ``model/method=simclr``, ``model.method.temperature``)."""

    name: str = "simclr"
    lambda_simclr: float = 1.0
    temperature: float = 0.1

    _non_negative = ("lambda_simclr",)
    _positive = ("temperature",)
    loss_weights = {"loss_model_simclr": "lambda_simclr"}


class SimCLRWorldModelLoss(DecoderFreeWorldModelLoss):
    """The shared world-model terms plus NT-Xent between ``k_t`` and the detached ``e_t`` over the ``B*T`` steps."""

    representation_keys = ("loss_model_simclr",)

    def __init__(self, world_model, *, settings: SimCLRSettings | None = None, temperature=None, **kwargs):
        super().__init__(world_model, **kwargs)
        settings = SimCLRSettings.merged(settings, temperature=temperature, owner=type(self).__name__)
        register_coefficients(self, lambda_simclr=settings.lambda_simclr, temperature=settings.temperature)

    def _representation(self, output):
        projection, embedding = self._projection_and_embedding(output)
        # (N, E) unit rows, N = B*T; the embedding is the target
        query = F.normalize(projection.flatten(0, 1).float(), dim=-1)
        key = F.normalize(embedding.flatten(0, 1).detach().float(), dim=-1)
        # (N, N) cosine similarities over the temperature; the positive of step i is its own embedding
        logits = query @ key.T / self.temperature
        labels = torch.arange(logits.shape[0], device=logits.device)
        return {"loss_model_simclr": self.lambda_simclr * F.cross_entropy(logits, labels)}


class Projection(nn.Module):
    def __init__(self, state_dim: int, belief_dim: int, embed_dim: int):
        super().__init__()
        self.linear = nn.Linear(state_dim + belief_dim, embed_dim)

    def forward(self, state: torch.Tensor, belief: torch.Tensor) -> torch.Tensor:
        return self.linear(torch.cat([state, belief], -1))


SIMCLR = register_method(
    RepresentationMethod(
        SimCLRSettings,
        "SimCLR",
        lambda world_model, nets, settings, weights: SimCLRWorldModelLoss(
            world_model, settings=settings, weights=weights
        ),
        (
            MethodNetwork(
                "projector",
                lambda sizes, settings: Projection(sizes.state_dim, sizes.belief_dim, sizes.embed_dim),
                out_key=("next", "projection"),
            ),
        ),
    ),
    replace=True,
)
