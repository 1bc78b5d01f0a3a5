"""WorldModelWeights: one validated weights object for every world-model loss, held as loss buffers."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from torchrl_r2 import DreamerNets, R2DreamerConfig, make_sample
from torchrl_r2.objectives import (
    BarlowTwinsWorldModelLoss,
    DreamerProUpdater,
    DreamerProWorldModelLoss,
    InfoNCEWorldModelLoss,
    ReconstructionWorldModelLoss,
)
from torchrl_r2.settings import WorldModelWeights

A = 2
SHARED = ("lambda_reward", "lambda_continue", "lambda_dynamic", "lambda_representation")


def _nets(method: str) -> DreamerNets:
    torch.manual_seed(0)
    return DreamerNets(R2DreamerConfig(size="tiny", method=method), action_dim=A)


def _loss(method: str, **kwargs):
    nets = _nets(method)
    world_model = nets.world_model()
    if method == "dreamerpro":
        loss = DreamerProWorldModelLoss(world_model, nets.encoder, nets.prototype_heads, **kwargs)
        DreamerProUpdater(loss)  # its EMA target has an updater, as in the agent
        return loss
    return {
        "r2dreamer": BarlowTwinsWorldModelLoss,
        "infonce": InfoNCEWorldModelLoss,
        "dreamer": ReconstructionWorldModelLoss,
    }[method](world_model, **kwargs)


def _sample(method: str):
    config = R2DreamerConfig(size="tiny", method=method)
    return make_sample(config, A, batch=2, length=3, generator=torch.Generator().manual_seed(1))


class TestWorldModelWeights:
    def test_paper_defaults(self):
        assert dataclasses.astuple(WorldModelWeights()) == (1.0, 1.0, 1.0, 0.1, 1.0, 0.0)

    @pytest.mark.parametrize("name", [f.name for f in dataclasses.fields(WorldModelWeights)])
    @pytest.mark.parametrize("value", [float("nan"), float("inf"), -1.0])
    def test_refuses_nan_inf_and_negative(self, name, value):
        with pytest.raises(ValueError, match=name):
            WorldModelWeights(**{name: value})

    def test_refuses_a_string(self):
        with pytest.raises(TypeError, match=r"free_bits must be a number, got '1' \(str\)"):
            WorldModelWeights(free_bits="1")

    def test_kl_unimix_below_one(self):
        with pytest.raises(ValueError, match=r"kl_unimix must be in \[0, 1\), got 1.0"):
            WorldModelWeights(kl_unimix=1.0)

    def test_torchrl_name_of_the_kl_mixture(self):
        assert WorldModelWeights.merged(None, {"unimix": 0.01}, owner="Loss") == WorldModelWeights(kl_unimix=0.01)
        with pytest.raises(TypeError, match="unimix is TorchRL's name of kl_unimix; give one"):
            WorldModelWeights.merged(None, {"unimix": 0.01, "kl_unimix": 0.01}, owner="Loss")

    def test_frozen(self):
        with pytest.raises(dataclasses.FrozenInstanceError):
            WorldModelWeights().free_bits = 0.0


@pytest.mark.parametrize("method", ["r2dreamer", "infonce", "dreamer", "dreamerpro"])
class TestEveryWorldModelLoss:
    def test_weights_object_and_keywords_agree(self, method):
        weights = WorldModelWeights(lambda_reward=0.5, lambda_representation=0.3, free_bits=0.5, kl_unimix=0.01)
        by_object = _loss(method, weights=weights)
        by_keywords = _loss(method, lambda_reward=0.5, lambda_representation=0.3, free_bits=0.5, unimix=0.01)
        for loss in (by_object, by_keywords):
            assert (loss.free_bits, loss.unimix) == (0.5, 0.01)
            assert [float(getattr(loss, name)) for name in SHARED] == pytest.approx([0.5, 1.0, 1.0, 0.3])
        # Keywords apply over the object.
        assert float(_loss(method, weights=weights, lambda_reward=2.0).lambda_reward) == 2.0

    def test_unknown_keyword_names_the_weights(self, method):
        with pytest.raises(TypeError, match=r"unknown keyword arguments \['lambda_rewrd'\].*'lambda_reward'"):
            _loss(method, lambda_rewrd=1.0)

    def test_nan_refused(self, method):
        with pytest.raises(ValueError, match="lambda_dynamic must be >= 0, got nan"):
            _loss(method, lambda_dynamic=float("nan"))

    def test_coefficients_are_buffers_out_of_the_state_dict(self, method):
        loss = _loss(method)
        buffers = dict(loss.named_buffers())
        assert set(SHARED) <= set(buffers)
        assert not set(SHARED) & set(loss.state_dict())
        loss.to(torch.float64)
        assert all(getattr(loss, name).dtype == torch.float64 for name in SHARED)

    def test_scheduling_updates_the_buffer_in_place(self, method):
        loss = _loss(method)
        buffer = loss.lambda_reward
        torch.manual_seed(0)
        before, _ = loss(_sample(method))
        loss.lambda_reward = 0.0
        torch.manual_seed(0)
        after, _ = loss(_sample(method))
        assert loss.lambda_reward is buffer and float(buffer) == 0.0
        assert after["loss_model_reward"].item() == 0.0 < before["loss_model_reward"].item()
        torch.testing.assert_close(after["loss_model_dynamic"], before["loss_model_dynamic"])

    def test_own_coefficients_schedulable(self, method):
        loss = _loss(method)
        own = {
            "r2dreamer": "lambda_barlow",
            "infonce": "lambda_infonce",
            "dreamer": "lambda_reconstruction",
            "dreamerpro": "lambda_swav",
        }[method]
        buffer = getattr(loss, own)
        setattr(loss, own, 0.25)
        assert getattr(loss, own) is buffer and float(buffer) == 0.25
        assert own not in loss.state_dict()
