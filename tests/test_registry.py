"""The method registry: each built-in method is one entry, and a new method is one registration call.

``tests/test_toy_method.py`` trains a method with settings of its own, through the Hydra recipe too.
"""
from __future__ import annotations

from dataclasses import dataclass

import pytest
import torch
from tensordict.utils import NestedKey
from torch import nn

from torchrl_r2 import (
    DreamerNets,
    R2DreamerConfig,
    RepresentationMethod,
    get_method,
    make_agent,
    make_sample,
    method_names,
    register_method,
)
from torchrl_r2.loss_settings import MethodSettings
from torchrl_r2.methods import Head, method_settings, unregister_method
from torchrl_r2.objectives import BarlowTwinsConfig, DecoderFreeWorldModelLoss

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


@dataclass
class _Width(MethodSettings):
    """A method's settings: one field."""

    width: int = 4

    _at_least_one = ("width",)


class _CountingUpdater:
    """A per-update step (as DreamerPro's EMA): counts the optimiser steps."""

    def __init__(self):
        self.steps = 0

    def init_(self):
        pass

    def step(self):
        self.steps += 1


TOY_HEAD = Head("toy_predictor", lambda nets, settings: _Predictor(nets.state_dim, nets.belief_dim, nets.embed_dim),
                out_key=("next", "toy_prediction"))
NO_LOSS = get_method("none").build_loss


@pytest.fixture
def toy():
    method = register_method(
        RepresentationMethod(
            "toy",
            "Toy",
            lambda world_model, nets, settings, weights: _ToyLoss(world_model, weights=weights),
            heads=(TOY_HEAD,),
            build_updater=lambda loss, settings: _CountingUpdater(),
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

    def test_the_names_follow_the_registry(self, toy):
        assert method_names()[-1] == "toy" and get_method("toy") is toy
        unregister_method("toy")
        assert "toy" not in method_names()
        with pytest.raises(ValueError, match=r"rep_loss='toy' is unknown; choose one of \('r2dreamer'"):
            R2DreamerConfig(rep_loss="toy")
        register_method(toy)  # for the fixture's clean-up

    def test_flags_are_checked_by_the_builders_and_the_trainer(self, toy):
        from torchrl_r2.training import TrainConfig, TrainSettings, Trainer

        register_method(RepresentationMethod(**{**vars(toy), "pixels_only": True, "augments_itself": True}),
                        replace=True)
        with pytest.raises(ValueError, match=r"rep_loss='toy' \(Toy\) augments images and needs pixel observations"):
            make_agent(_config("toy"), A, observation_shape=(5,))
        with pytest.raises(ValueError, match="random_shift=2 with model.rep_loss='toy': Toy already augments"):
            Trainer(_config("toy"), TrainConfig(train=TrainSettings(random_shift=2)))


class TestRegistration:
    def test_a_taken_name_needs_replace(self, toy):
        with pytest.raises(ValueError, match="rep_loss='toy' is already registered; pass replace=True"):
            register_method(toy)
        assert register_method(toy, replace=True) is toy

    def test_heads_must_be_heads_with_distinct_names(self):
        with pytest.raises(ValueError, match="heads must be Head entries with distinct names"):
            register_method(RepresentationMethod("bad", "Bad", NO_LOSS, heads=(TOY_HEAD, TOY_HEAD)))
        assert "bad" not in method_names()

    def test_a_head_may_not_take_a_shared_network_name(self):
        clash = Head("reward", lambda nets, settings: nn.Linear(1, 1))
        register_method(RepresentationMethod("clash", "Clash", NO_LOSS, heads=(clash,)))
        try:
            with pytest.raises(ValueError, match="head named 'reward', which DreamerNets uses itself"):
                DreamerNets(_config("clash"), A)
        finally:
            unregister_method("clash")

    def test_settings_are_a_method_settings_dataclass_with_an_identifier(self):
        with pytest.raises(TypeError, match="settings must be a dataclass subclassing MethodSettings"):
            register_method(RepresentationMethod("bad", "Bad", NO_LOSS, settings=dict))
        with pytest.raises(ValueError, match="settings_name must be a Python identifier, got 'my-settings'"):
            register_method(RepresentationMethod("bad", "Bad", NO_LOSS, settings=_Width, settings_name="my-settings"))
        with pytest.raises(ValueError, match="settings_name 'barlow_twins' holds the BarlowTwinsConfig of rep_loss='r2dreamer'"):
            register_method(RepresentationMethod("bad", "Bad", NO_LOSS, settings=_Width, settings_name="barlow_twins"))
        assert "bad" not in method_names()

    def test_a_settings_name_may_not_be_a_config_field(self):
        register_method(RepresentationMethod("clash", "Clash", NO_LOSS, settings=_Width, settings_name="size"))
        try:
            with pytest.raises(ValueError, match="settings_name 'size' .* is a field of R2DreamerConfig itself"):
                R2DreamerConfig()
        finally:
            unregister_method("clash")

    def test_two_methods_may_share_settings(self):
        register_method(RepresentationMethod("twin", "Twin", NO_LOSS, settings=BarlowTwinsConfig,
                                             settings_name="barlow_twins"))
        try:
            config = R2DreamerConfig(rep_loss="twin", barlow_twins={"lambda_barlow": 0.2})
            assert config.settings_of(get_method("twin")) is config.barlow_twins
            assert list(method_settings()).count("barlow_twins") == 1
        finally:
            unregister_method("twin")

    def test_a_config_built_before_the_registration(self):
        before = R2DreamerConfig(size="tiny")
        register_method(RepresentationMethod("late", "Late", NO_LOSS, settings=_Width))
        try:
            assert R2DreamerConfig(rep_loss="late").late == _Width()
            with pytest.raises(ValueError, match="rep_loss='late' was registered after this config was built"):
                before.replace(rep_loss="late")
        finally:
            unregister_method("late")

    def test_unknown_names(self):
        with pytest.raises(ValueError, match=r"rep_loss='vae' is unknown; choose one of \('r2dreamer', 'dreamer'"):
            get_method("vae")
        with pytest.raises(ValueError, match="rep_loss='vae' is unknown"):
            unregister_method("vae")
        with pytest.raises(TypeError, match="takes a RepresentationMethod, got str"):
            register_method("vae")


class TestBuiltInMethods:
    def test_each_method_is_one_entry(self):
        assert method_names() == ("r2dreamer", "dreamer", "infonce", "dreamerpro", "none")
        heads = {name: [head.name for head in get_method(name).heads] for name in method_names()}
        assert heads == {
            "r2dreamer": ["projector"], "dreamer": ["decoder"], "infonce": ["projector"],
            "dreamerpro": ["prototype_heads"], "none": [],
        }
        settings = {name: get_method(name).settings_name for name in method_names()}
        assert settings == {
            "r2dreamer": "barlow_twins", "dreamer": "reconstruction", "infonce": "infonce",
            "dreamerpro": "dreamer_pro", "none": None,
        }
        names = method_names()
        assert [name for name in names if get_method(name).build_updater] == ["dreamerpro"]
        assert [name for name in names if get_method(name).pixels_only] == ["dreamerpro"]
        assert [name for name in names if get_method(name).augments_itself] == ["dreamerpro"]

    def test_each_method_module_registers_itself(self):
        from torchrl_r2.methods import dreamer, dreamerpro, infonce, none, r2dreamer

        entries = (r2dreamer.R2DREAMER, dreamer.DREAMER, infonce.INFONCE, dreamerpro.DREAMERPRO,
                   none.NO_REPRESENTATION)
        assert tuple(entry.name for entry in entries) == method_names()
        assert all(get_method(entry.name) is entry for entry in entries)

    @pytest.mark.parametrize("rep_loss", ["r2dreamer", "dreamer", "infonce", "dreamerpro"])
    def test_settings_reach_the_loss(self, rep_loss):
        settings_field = get_method(rep_loss).settings_name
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
