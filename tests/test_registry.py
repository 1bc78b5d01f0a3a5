"""The registries: one generic ``Registry[T]``; the method registry, where each built-in method is one entry.

``tests/test_toy_method.py`` trains a method from outside the package, through the Hydra recipe too.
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
from torchrl_r2.envs import SUITES
from torchrl_r2.methods import METHODS, MethodNetwork
from torchrl_r2.objectives import DecoderFreeWorldModelLoss
from torchrl_r2.registry import Registry
from torchrl_r2.settings import MethodSettings
from torchrl_r2.training.collection_modes import COLLECTION_MODES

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
class _ToySettings(MethodSettings):
    """The toy method's settings: its name and the weight of its term."""

    name: str = "toy"
    lambda_toy: float = 0.5

    loss_weights = {"loss_model_toy": "lambda_toy"}


@dataclass
class _Nameless(MethodSettings):
    """Settings that forget to name their method."""

    width: int = 4


class _CountingUpdater:
    """A per-update step (as DreamerPro's EMA): counts the optimiser steps."""

    def __init__(self):
        self.steps = 0

    def init_(self):
        pass

    def step(self):
        self.steps += 1


TOY_NETWORK = MethodNetwork(
    "toy_predictor",
    lambda sizes, settings: _Predictor(sizes.state_dim, sizes.belief_dim, sizes.embed_dim),
    out_key=("next", "toy_prediction"),
)
NO_LOSS = get_method("none").build_loss


def _settings(name: str) -> type[MethodSettings]:
    return dataclass(
        type(f"{name.title()}Settings", (MethodSettings,), {"__annotations__": {"name": "str"}, "name": name})
    )


@pytest.fixture
def toy():
    method = register_method(
        RepresentationMethod(
            _ToySettings,
            "Toy",
            lambda world_model, nets, settings, weights: _ToyLoss(world_model, weights=weights),
            (TOY_NETWORK,),
            build_updater=lambda loss, settings: _CountingUpdater(),
        )
    )
    yield method
    METHODS.unregister("toy")


def _config(method) -> R2DreamerConfig:
    return R2DreamerConfig(size="tiny", method=method, imagination_horizon=2, warmup_updates=0, lr=1e-3)


class TestRegistry:
    def test_the_three_tables_are_one_kind(self):
        assert all(isinstance(table, Registry) for table in (METHODS, SUITES, COLLECTION_MODES))
        assert list(COLLECTION_MODES) == ["sync", "async"] and repr(COLLECTION_MODES) == "('sync', 'async')"

    def test_a_registry_is_a_read_only_mapping(self):
        with pytest.raises(TypeError):
            METHODS["x"] = get_method("none")
        assert METHODS["none"] is get_method("none") and "r2dreamer" in METHODS and len(METHODS) == 5

    def test_an_entry_of_another_kind_is_refused(self):
        with pytest.raises(TypeError, match="an entry must be a RepresentationMethod, got str"):
            register_method("vae")


class TestToyMethod:
    def test_one_registration_trains_an_update(self, toy):
        torch.manual_seed(0)
        agent = make_agent(_config("toy"), A)
        network = agent.nets.toy_predictor
        before = network.linear.weight.detach().clone()
        metrics = agent.update(make_sample(agent.config, A, batch=2, length=4))
        assert torch.isfinite(metrics["loss_model_toy"]) and metrics["loss_model_toy"] > 0
        assert {"loss_model_reward", "loss_model_dynamic", "loss_actor", "loss_value"} <= set(metrics.keys())
        assert not torch.equal(network.linear.weight.detach(), before)  # the network is trained
        assert agent.model_updater.steps == 1
        assert agent.nets.projector is None and agent.nets.decoder is None
        assert "toy_predictor" in agent.nets.parameter_counts()

    def test_the_names_follow_the_registry(self, toy):
        assert method_names()[-1] == "toy" and get_method("toy") is toy and toy.name == "toy"
        assert _config("toy").method == _ToySettings()
        METHODS.unregister("toy")
        assert "toy" not in method_names()
        with pytest.raises(ValueError, match=r"model.method='toy' is unknown; choose one of \('r2dreamer'"):
            R2DreamerConfig(method="toy")
        with pytest.raises(ValueError, match=r"model.method='toy' is unknown"):
            R2DreamerConfig(method=_ToySettings())
        register_method(toy)  # for the fixture's clean-up

    def test_a_config_may_be_built_before_the_registration(self):
        before = R2DreamerConfig(size="tiny")
        late = register_method(RepresentationMethod(_settings("late"), "Late", NO_LOSS))
        try:
            assert before.replace(method="late").method == late.settings()
        finally:
            METHODS.unregister("late")

    def test_the_flags_are_checked_for_a_run(self, toy):
        from torchrl_r2.training import RunConfig, RunEnvSettings, TrainSettings
        from torchrl_r2.training.run_config import check_compatible

        register_method(
            RepresentationMethod(**{**vars(toy), "pixels_only": True, "augments_itself": True}), replace=True
        )
        states = RunConfig(env=RunEnvSettings(task="cartpole_balance", from_pixels=False))
        with pytest.raises(
            ValueError, match=r"model.method='toy' \(Toy\) augments images and needs pixel observations"
        ):
            check_compatible(_config("toy"), states)
        with pytest.raises(ValueError, match="random_shift=2 with model.method='toy': Toy already augments"):
            check_compatible(_config("toy"), RunConfig(train=TrainSettings(random_shift=2)))


class TestRegistration:
    def test_a_taken_name_needs_replace(self, toy):
        with pytest.raises(ValueError, match="model.method='toy' is already registered; pass replace=True"):
            register_method(toy)
        assert register_method(toy, replace=True) is toy

    def test_networks_must_have_distinct_names(self):
        with pytest.raises(ValueError, match="networks must be MethodNetwork entries with distinct names"):
            register_method(RepresentationMethod(_settings("bad"), "Bad", NO_LOSS, (TOY_NETWORK, TOY_NETWORK)))
        assert "bad" not in method_names()

    def test_a_network_may_not_take_a_shared_network_name(self):
        clash = MethodNetwork("reward", lambda sizes, settings: nn.Linear(1, 1))
        register_method(RepresentationMethod(_settings("clash"), "Clash", NO_LOSS, (clash,)))
        try:
            with pytest.raises(ValueError, match="network named 'reward', which DreamerNets uses itself"):
                DreamerNets(_config("clash"), A)
        finally:
            METHODS.unregister("clash")

    def test_settings_are_a_method_settings_dataclass_that_names_its_method(self):
        with pytest.raises(TypeError, match="settings must be a dataclass subclassing MethodSettings"):
            register_method(RepresentationMethod(dict, "Bad", NO_LOSS))
        with pytest.raises(ValueError, match="_Nameless gives its field name no default"):
            register_method(RepresentationMethod(_Nameless, "Bad", NO_LOSS))
        assert "bad" not in method_names()

    def test_unknown_names(self):
        with pytest.raises(ValueError, match=r"model.method='vae' is unknown; choose one of \('r2dreamer', 'dreamer'"):
            get_method("vae")
        with pytest.raises(ValueError, match="model.method='vae' is unknown"):
            METHODS.unregister("vae")


class TestBuiltInMethods:
    def test_each_method_is_one_entry(self):
        assert method_names() == ("r2dreamer", "dreamer", "infonce", "dreamerpro", "none")
        networks = {name: [network.name for network in get_method(name).networks] for name in method_names()}
        assert networks == {
            "r2dreamer": ["projector"],
            "dreamer": ["decoder"],
            "infonce": ["projector"],
            "dreamerpro": ["prototype_heads"],
            "none": [],
        }
        settings = {name: get_method(name).settings.__name__ for name in method_names()}
        assert settings == {
            "r2dreamer": "BarlowTwinsSettings",
            "dreamer": "ReconstructionSettings",
            "infonce": "InfoNCESettings",
            "dreamerpro": "DreamerProSettings",
            "none": "NoRepresentationSettings",
        }
        names = method_names()
        assert [name for name in names if get_method(name).build_updater] == ["dreamerpro"]
        assert [name for name in names if get_method(name).pixels_only] == ["dreamerpro"]
        assert [name for name in names if get_method(name).augments_itself] == ["dreamerpro"]

    def test_each_method_module_registers_itself(self):
        from torchrl_r2.methods import dreamer, dreamerpro, infonce, none, r2dreamer

        entries = (r2dreamer.R2DREAMER, dreamer.DREAMER, infonce.INFONCE, dreamerpro.DREAMERPRO, none.NO_REPRESENTATION)
        assert tuple(entry.name for entry in entries) == method_names()
        assert all(get_method(entry.name) is entry for entry in entries)

    @pytest.mark.parametrize("method", ["r2dreamer", "dreamer", "infonce", "dreamerpro"])
    def test_settings_reach_the_loss(self, method):
        settings = get_method(method).settings
        weight = next(iter(settings.loss_weights.values()))  # its first weight
        config = R2DreamerConfig(size="tiny", method={"name": method, weight: 0.5})
        loss = make_agent(config, A).loss_module.model_loss
        assert float(getattr(loss, weight)) == 0.5

    def test_dreamer_pro_settings_reach_heads_and_updater(self):
        config = R2DreamerConfig(
            size="tiny",
            method={"name": "dreamerpro", "num_prototypes": 7, "prototype_dim": 3, "target_encoder_tau": 0.5},
        )
        agent = make_agent(config, A)
        assert agent.nets.prototype_heads.prototypes.shape == (7, 3)
        assert agent.model_updater.eps == pytest.approx(0.5)
