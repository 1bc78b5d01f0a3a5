"""A new representation method is this one file: its settings, its head, its loss and its registry entry.

The toy is SimCLR-style: the NT-Xent (normalised temperature-scaled cross-entropy) between
the projection of the RSSM state and the detached image embedding, with one setting, the
temperature. Registered here, it trains through ``make_agent`` and through the Hydra recipe
(``model.method=simclr model.simclr.temperature=...``) with no other file touched.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from torchrl_r2 import R2DreamerConfig, RepresentationMethod, make_agent, make_sample, register_method
from torchrl_r2.loss_settings import MethodSettings
from torchrl_r2.methods import Head, unregister_method
from torchrl_r2.objectives import DecoderFreeWorldModelLoss
from torchrl_r2.objectives.weights import register_coefficients

CONFIGS = Path(__file__).resolve().parents[1] / "examples" / "configs"
A = 2


@dataclass
class SimCLRSettings(MethodSettings):
    """The toy's one setting (Hydra ``model.simclr.temperature``)."""

    temperature: float = 0.1

    _positive = ("temperature",)


class SimCLRWorldModelLoss(DecoderFreeWorldModelLoss):
    """The shared world-model terms plus NT-Xent between ``k_t`` and the detached ``e_t`` over the ``B*T`` steps."""

    representation_keys = ("loss_model_simclr",)

    def __init__(self, world_model, *, settings: SimCLRSettings | None = None, temperature=None, **kwargs):
        super().__init__(world_model, **kwargs)
        settings = SimCLRSettings.merged(settings, temperature=temperature, owner=type(self).__name__)
        register_coefficients(self, temperature=settings.temperature)

    def _representation(self, output):
        projection, embedding = self._projection_and_embedding(output)
        # (N, E) unit rows, N = B*T; the embedding is the target
        query = F.normalize(projection.flatten(0, 1).float(), dim=-1)
        key = F.normalize(embedding.flatten(0, 1).detach().float(), dim=-1)
        # (N, N) cosine similarities over the temperature; the positive of step i is its own embedding
        logits = query @ key.T / self.temperature
        labels = torch.arange(logits.shape[0], device=logits.device)
        return {"loss_model_simclr": F.cross_entropy(logits, labels)}


class _Projection(nn.Module):
    def __init__(self, state_dim: int, belief_dim: int, embed_dim: int):
        super().__init__()
        self.linear = nn.Linear(state_dim + belief_dim, embed_dim)

    def forward(self, state: torch.Tensor, belief: torch.Tensor) -> torch.Tensor:
        return self.linear(torch.cat([state, belief], -1))


SIMCLR = RepresentationMethod(
    "simclr",
    "SimCLR",
    lambda world_model, nets, settings, weights: SimCLRWorldModelLoss(world_model, settings=settings, weights=weights),
    heads=(Head("projector", lambda nets, settings: _Projection(nets.state_dim, nets.belief_dim, nets.embed_dim),
                out_key=("next", "projection")),),
    settings=SimCLRSettings,
)


@pytest.fixture
def simclr():
    yield register_method(SIMCLR)
    unregister_method("simclr")


def _updated(config: R2DreamerConfig) -> tuple[dict, torch.nn.Module]:
    torch.manual_seed(0)
    agent = make_agent(config, A)
    before = agent.nets.projector.linear.weight.detach().clone()
    metrics = agent.update(make_sample(config, A, batch=2, length=4))
    assert not torch.equal(agent.nets.projector.linear.weight, before)  # the head is trained
    return metrics, agent.loss_module.model_loss


def test_trains_through_make_agent(simclr):
    config = R2DreamerConfig(size="tiny", rep_loss="simclr", simclr={"temperature": 0.5}, imagination_horizon=2)
    assert config.simclr == SimCLRSettings(temperature=0.5)
    metrics, loss = _updated(config)
    assert torch.isfinite(metrics["loss_model_simclr"]) and metrics["loss_model_simclr"] > 0
    assert float(loss.temperature) == 0.5
    with pytest.raises(ValueError, match="SimCLRSettings.temperature must be > 0, got 0.0"):
        config.replace(simclr={"temperature": 0.0})


def test_trains_through_the_hydra_recipe(simclr):
    hydra = pytest.importorskip("hydra")
    from omegaconf import OmegaConf

    from torchrl_r2.training.run_config import configs_from_dict
    from torchrl_r2.training.recipe import register_recipe

    register_recipe()  # the schema now has model.simclr
    try:
        overrides = ["model.method=simclr", "model.simclr.temperature=0.25", "model.size=tiny",
                     "model.imagination_horizon=2"]
        with hydra.initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
            composed = hydra.compose(config_name="config", overrides=overrides)
        model, _ = configs_from_dict(OmegaConf.to_container(composed, resolve=True), run_dir="unused")
        assert (model.rep_loss, model.simclr.temperature) == ("simclr", 0.25)
        metrics, loss = _updated(model)
        assert torch.isfinite(metrics["loss_model_simclr"]) and float(loss.temperature) == 0.25
    finally:
        unregister_method("simclr")
        register_recipe()  # the other tests' schema, without the toy
        register_method(SIMCLR)  # for the fixture's clean-up
