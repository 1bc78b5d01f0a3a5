"""The method registry: each built-in method is one entry, and a new method is one registration call."""
from __future__ import annotations

from dataclasses import dataclass

import pytest
import torch
from tensordict.utils import NestedKey
from torch import nn

from torchrl_r2 import (
    MODEL_LOSSES,
    MODEL_UPDATERS,
    REP_LOSSES,
    DreamerNets,
    R2DreamerConfig,
    RepresentationMethod,
    get_method,
    make_agent,
    make_sample,
    register_method,
)
from torchrl_r2.objectives import DecoderFreeWorldModelLoss
from torchrl_r2.registry import Head, unregister_method

A = 2


class _Predictor(nn.Module):
    """``[state, belief] -> embedding``: the toy method's only network."""

    def __init__(self, state_dim: int, belief_dim: int, embed_dim: int):
        super().__init__()
        self.linear = nn.Linear(state_dim + belief_dim, embed_dim)

    def forward(self, state: torch.Tensor, belief: torch.Tensor) -> torch.Tensor:
        return self.linear(torch.cat([state, belief], -1))


class _ToyLoss(DecoderFreeWorldModelLoss):
    """The shared terms plus a squared error between the latent's prediction and the detached embedding."""

    @dataclass
    class _AcceptedKeys(DecoderFreeWorldModelLoss._AcceptedKeys):
        prediction: NestedKey = "toy_prediction"

    default_keys = _AcceptedKeys
    representation_keys = ("loss_model_toy",)

    def _representation(self, output):
        prediction = output.get(("next", self.tensor_keys.prediction))
        embedding = output.get(("next", self.tensor_keys.encoded_latents)).detach()
        return {"loss_model_toy": 0.5 * (prediction - embedding).pow(2).mean()}


class _CountingUpdater:
    """A per-update step (as DreamerPro's EMA): counts the optimiser steps."""

    def __init__(self):
        self.steps = 0

    def init_(self):
        pass

    def step(self):
        self.steps += 1


TOY_HEAD = Head("toy_predictor", lambda nets: _Predictor(nets.state_dim, nets.belief_dim, nets.embed_dim),
                out_key=("next", "toy_prediction"))


@pytest.fixture
def toy():
    method = register_method(
        RepresentationMethod(
            "toy",
            "Toy",
            lambda config, world_model, nets: _ToyLoss(world_model, weights=config.world_model_weights),
            heads=(TOY_HEAD,),
            build_updater=lambda config, loss: _CountingUpdater(),
        )
    )
    yield method
    unregister_method("toy")


def _config(rep_loss: str) -> R2DreamerConfig:
    return R2DreamerConfig(size="tiny", rep_loss=rep_loss, imagination_horizon=2, warmup_updates=0, lr=1e-3)


class TestToyMethod:
    def test_one_registration_trains_an_update(self, toy):
        torch.manual_seed(0)
        agent = make_agent(_config("toy"), A)
        head = agent.nets.toy_predictor
        before = head.linear.weight.detach().clone()
        metrics = agent.update(make_sample(agent.config, A, batch=2, length=4))
        assert torch.isfinite(metrics["loss_model_toy"]) and metrics["loss_model_toy"] > 0
        assert {"loss_model_reward", "loss_model_dynamic", "loss_actor", "loss_value"} <= set(metrics.keys())
        assert not torch.equal(head.linear.weight.detach(), before)  # the head is trained
        assert agent.model_updater.steps == 1
        assert agent.nets.projector is None and agent.nets.decoder is None
        assert "toy_predictor" in agent.nets.parameter_counts()

    def test_the_views_follow_the_registry(self, toy):
        assert "toy" in REP_LOSSES and REP_LOSSES[-1] == "toy"
        assert MODEL_LOSSES["toy"] is toy.build_loss and MODEL_UPDATERS["toy"] is toy.build_updater
        unregister_method("toy")
        assert "toy" not in REP_LOSSES and "toy" not in MODEL_LOSSES
        with pytest.raises(ValueError, match=r"rep_loss='toy' is unknown; choose one of \('r2dreamer'"):
            R2DreamerConfig(rep_loss="toy")
        register_method(toy)  # for the fixture's clean-up

    def test_flags_are_checked_by_the_builders_and_the_trainer(self, toy):
        from torchrl_r2.training import TrainConfig, Trainer

        register_method(RepresentationMethod(**{**vars(toy), "pixels_only": True, "augments_itself": True}),
                        replace=True)
        with pytest.raises(ValueError, match=r"rep_loss='toy' \(Toy\) augments images and needs pixel observations"):
            make_agent(_config("toy"), A, observation_shape=(5,))
        with pytest.raises(ValueError, match="random_shift=2 with model.rep_loss='toy': Toy already augments"):
            Trainer(_config("toy"), TrainConfig(random_shift=2))


class TestRegistration:
    def test_a_taken_name_needs_replace(self, toy):
        with pytest.raises(ValueError, match="rep_loss='toy' is already registered; pass replace=True"):
            register_method(toy)
        assert register_method(toy, replace=True) is toy

    def test_heads_must_be_heads_with_distinct_names(self):
        with pytest.raises(ValueError, match="heads must be Head entries with distinct names"):
            register_method(RepresentationMethod("bad", "Bad", MODEL_LOSSES["none"], heads=(TOY_HEAD, TOY_HEAD)))
        assert "bad" not in REP_LOSSES

    def test_a_head_may_not_take_a_shared_network_name(self):
        clash = Head("reward", lambda nets: nn.Linear(1, 1))
        register_method(RepresentationMethod("clash", "Clash", MODEL_LOSSES["none"], heads=(clash,)))
        try:
            with pytest.raises(ValueError, match="head named 'reward', which DreamerNets uses itself"):
                DreamerNets(_config("clash"), A)
        finally:
            unregister_method("clash")

    def test_settings_must_be_a_config_field(self):
        register_method(RepresentationMethod("unset", "Unset", MODEL_LOSSES["none"], settings="unset_settings"))
        try:
            with pytest.raises(ValueError, match=r"R2DreamerConfig.unset_settings, which is not a field"):
                R2DreamerConfig(rep_loss="unset")
        finally:
            unregister_method("unset")

    def test_unknown_names(self):
        with pytest.raises(ValueError, match=r"rep_loss='vae' is unknown; choose one of \('r2dreamer', 'dreamer'"):
            get_method("vae")
        with pytest.raises(ValueError, match="rep_loss='vae' is unknown"):
            unregister_method("vae")
        with pytest.raises(TypeError, match="takes a RepresentationMethod, got str"):
            register_method("vae")


class TestBuiltInMethods:
    def test_each_method_is_one_entry(self):
        assert tuple(REP_LOSSES) == ("r2dreamer", "dreamer", "infonce", "dreamerpro", "none")
        heads = {name: [head.name for head in get_method(name).heads] for name in REP_LOSSES}
        assert heads == {
            "r2dreamer": ["projector"], "dreamer": ["decoder"], "infonce": ["projector"],
            "dreamerpro": ["prototype_heads"], "none": [],
        }
        settings = {name: get_method(name).settings for name in REP_LOSSES}
        assert settings == {
            "r2dreamer": "barlow_twins", "dreamer": "reconstruction", "infonce": "infonce",
            "dreamerpro": "dreamer_pro", "none": None,
        }
        assert list(MODEL_UPDATERS) == ["dreamerpro"]
        assert [name for name in REP_LOSSES if get_method(name).pixels_only] == ["dreamerpro"]
        assert [name for name in REP_LOSSES if get_method(name).augments_itself] == ["dreamerpro"]

    @pytest.mark.parametrize("rep_loss", ["r2dreamer", "dreamer", "infonce", "dreamerpro"])
    def test_settings_reach_the_loss(self, rep_loss):
        settings_field = get_method(rep_loss).settings
        config = R2DreamerConfig(size="tiny", rep_loss=rep_loss)
        name = next(iter(vars(getattr(config, settings_field))))  # its first weight
        changed = config.replace(**{settings_field: {name: 0.5}})
        loss = make_agent(changed, A).loss_module.model_loss
        assert float(getattr(loss, name)) == 0.5

    def test_dreamer_pro_settings_reach_heads_and_updater(self):
        config = R2DreamerConfig(size="tiny", rep_loss="dreamerpro",
                                 dreamer_pro={"num_prototypes": 7, "prototype_dim": 3, "target_encoder_tau": 0.5})
        agent = make_agent(config, A)
        assert agent.nets.prototype_heads.prototypes.shape == (7, 3)
        assert agent.model_updater.eps == pytest.approx(0.5)
