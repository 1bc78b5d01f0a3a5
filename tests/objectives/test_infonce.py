from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn

from torchrl_r2 import R2DreamerConfig, make_sample, make_world_model
from torchrl_r2.objectives import BarlowTwinsWorldModelLoss, InfoNCEWorldModelLoss

B, T, S, K, E = 2, 5, 3, 4, 6
_OUT = ["encoded_latents", "projection", "prior_logits", "posterior_logits", "reward_logits", "continue_pred"]


class _Stub(nn.Module):
    """Each world-model output is its own parameter, so gradients can be told apart."""

    def __init__(self):
        super().__init__()
        gen = torch.Generator().manual_seed(0)
        shapes = [(B, T, E), (B, T, E), (B, T, S, K), (B, T, S, K), (B, T, 255), (B, T, 1)]
        self.outputs = nn.ParameterList(nn.Parameter(torch.randn(*s, generator=gen)) for s in shapes)

    def forward(self, pixels):
        return tuple(p * 1 for p in self.outputs)


def _stub():
    return TensorDictModule(_Stub(), in_keys=[("next", "pixels")], out_keys=[("next", k) for k in _OUT])


def _sample():
    gen = torch.Generator().manual_seed(1)
    return TensorDict(
        {
            "next": {
                "pixels": torch.randint(0, 255, (B, T, 3, 4, 4), dtype=torch.uint8, generator=gen),
                "reward": torch.randn(B, T, 1, generator=gen),
                "terminated": torch.zeros(B, T, 1, dtype=torch.bool),
            }
        },
        [B, T],
    )


def _reference(projection: torch.Tensor, embedding: torch.Tensor) -> float:
    """Cross-entropy of raw dot products with the same step as positive, float64, row by row."""
    k = projection.detach().reshape(-1, E).double().numpy()
    e = embedding.detach().reshape(-1, E).double().numpy()
    total = 0.0
    for i in range(k.shape[0]):
        logits = e @ k[i]
        total += np.log(np.exp(logits - logits.max()).sum()) + logits.max() - logits[i]
    return total / k.shape[0]


class TestInfoNCEWorldModelLoss:
    def test_matches_independent_computation(self):
        world_model = _stub()
        losses, posterior = InfoNCEWorldModelLoss(world_model, lambda_infonce=0.7)(_sample())
        embedding, projection = world_model.module.outputs[0], world_model.module.outputs[1]
        expected = _reference(projection, embedding)
        assert losses["loss_model_infonce"].item() == pytest.approx(0.7 * expected, rel=1e-5)
        # The prediction and KL terms are the shared ones of the decoder-free base.
        barlow, _ = BarlowTwinsWorldModelLoss(world_model)(_sample())
        shared = ("loss_model_reward", "loss_model_continue", "loss_model_dynamic", "loss_model_representation")
        for key in shared:
            torch.testing.assert_close(losses[key], barlow[key])
        assert 0 <= losses["infonce_accuracy"].item() <= 1 and not losses["infonce_accuracy"].requires_grad
        assert posterior["next", "projection"].requires_grad

    def test_embedding_detached_projection_trained(self):
        world_model = _stub()
        losses, _ = InfoNCEWorldModelLoss(world_model)(_sample())
        losses["loss_model_infonce"].backward()
        embedding, projection = world_model.module.outputs[0], world_model.module.outputs[1]
        assert embedding.grad is None
        assert projection.grad.abs().sum() > 0

    def test_real_world_model_gradient_flow(self):
        cfg = R2DreamerConfig(size="tiny", method="infonce")
        world_model = make_world_model(cfg, action_dim=2)
        losses, _ = InfoNCEWorldModelLoss(world_model)(make_sample(cfg, action_dim=2, batch=2, length=4))
        losses["loss_model_infonce"].backward()
        parts = (("encoder", world_model[0]), ("rssm", world_model[1]), ("projector", world_model[2]))
        for name, module in parts:
            grads = [p.grad for p in module.parameters() if p.grad is not None]
            assert grads and sum(g.abs().sum() for g in grads) > 0, name

    def test_zero_weight_keeps_entry(self):
        losses, _ = InfoNCEWorldModelLoss(_stub(), lambda_infonce=0.0)(_sample())
        assert losses["loss_model_infonce"].item() == 0
        assert list(InfoNCEWorldModelLoss.representation_keys) == ["loss_model_infonce"]

    def test_set_keys(self):
        world_model = _stub()
        keys = world_model.out_keys
        world_model.out_keys = [("next", "k") if key[-1] == "projection" else key for key in keys]
        loss = InfoNCEWorldModelLoss(world_model)
        loss.set_keys(projection="k")
        reference, _ = InfoNCEWorldModelLoss(_stub())(_sample())
        losses, _ = loss(_sample())
        torch.testing.assert_close(losses["loss_model_infonce"], reference["loss_model_infonce"])
        loss.set_keys(projection=None)
        assert loss.tensor_keys.projection == "projection"

    def test_size_mismatch(self):
        cfg = R2DreamerConfig(size="tiny", method="infonce")
        world_model = make_world_model(cfg, action_dim=2)
        world_model[2].module.linear = nn.Linear(world_model[2].module.linear.in_features, 7, bias=False)
        with pytest.raises(ValueError, match="projector's output size"):
            InfoNCEWorldModelLoss(world_model)(make_sample(cfg, action_dim=2, batch=2, length=3))

    @pytest.mark.parametrize("value", [-1.0, float("nan")])
    def test_bad_weight(self, value):
        with pytest.raises(ValueError, match=f"lambda_infonce must be (>= 0|finite), got {value}"):
            InfoNCEWorldModelLoss(_stub(), lambda_infonce=value)
