from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import SymExpTwoHot

from torchrl_r2 import R2DreamerConfig, make_sample, make_world_model
from torchrl_r2.objectives import BarlowTwinsWorldModelLoss, barlow_twins_loss

B, T, S, K, E = 3, 5, 4, 6, 10


class _StubWorldModel(nn.Module):
    """Writes fixed logits from parameters: each output has its own parameter."""

    def __init__(self):
        super().__init__()
        gen = torch.Generator().manual_seed(0)
        self.embedding = nn.Parameter(torch.randn(B, T, E, generator=gen))
        self.projection = nn.Parameter(torch.randn(B, T, E, generator=gen))
        self.prior = nn.Parameter(torch.randn(B, T, S, K, generator=gen))
        self.posterior = nn.Parameter(torch.randn(B, T, S, K, generator=gen))
        self.reward = nn.Parameter(torch.randn(B, T, 255, generator=gen))
        self.cont = nn.Parameter(torch.randn(B, T, 1, generator=gen))

    def forward(self, pixels):
        return (
            self.embedding * 1,
            self.projection * 1,
            self.prior * 1,
            self.posterior * 1,
            self.reward * 1,
            self.cont * 1,
        )


def _stub_world_model():
    out = ["encoded_latents", "projection", "prior_logits", "posterior_logits", "reward_logits", "continue_pred"]
    return TensorDictModule(_StubWorldModel(), in_keys=[("next", "pixels")], out_keys=[("next", k) for k in out])


def _stub_sample():
    gen = torch.Generator().manual_seed(1)
    terminated = torch.zeros(B, T, 1, dtype=torch.bool)
    terminated[0, -1] = True
    return TensorDict(
        {
            "next": {
                "pixels": torch.randint(0, 255, (B, T, 3, 4, 4), dtype=torch.uint8, generator=gen),
                "reward": torch.randn(B, T, 1, generator=gen) * 5,
                "terminated": terminated,
            }
        },
        [B, T],
    )


def _kl(p_logits, q_logits, unimix):
    """KL of the (unimix) categoricals summed over S, float64: [B, T, S, K] -> [B, T]."""
    p = (1 - unimix) * p_logits.double().softmax(-1) + unimix / p_logits.shape[-1]
    q = (1 - unimix) * q_logits.double().softmax(-1) + unimix / q_logits.shape[-1]
    return (p * (p.log() - q.log())).sum((-1, -2))


def _two_hot_nll(logits, target):
    """Two-hot NLL with bins symexp(linspace(-20, 20, 255)), written from the definition."""
    bins = torch.sign(lin := torch.linspace(-20, 20, 255)) * (torch.exp(lin.abs()) - 1)
    out = torch.empty(target.shape)
    logp = logits.log_softmax(-1)
    for idx in range(target.numel()):
        x = target.reshape(-1)[idx].item()
        below = int((bins <= x).sum().item()) - 1
        above = below + 1
        row = logp.reshape(-1, 255)[idx]
        w_above = (x - bins[below].item()) / (bins[above].item() - bins[below].item())
        out.reshape(-1)[idx] = -((1 - w_above) * row[below] + w_above * row[above])
    return out


class TestBarlowTwinsWorldModelLoss:
    @pytest.mark.parametrize("unimix", [None, 0.01])  # None: the default, the raw logits' KL
    def test_terms_match_independent_computation(self, unimix):
        world_model = _stub_world_model()
        kwargs = {} if unimix is None else {"unimix": unimix}
        loss = BarlowTwinsWorldModelLoss(world_model, free_bits=0.5, **kwargs)
        sample = _stub_sample()
        losses, posterior = loss(sample)
        assert all(v.shape == torch.Size([1]) for v in losses.values())  # as TorchRL's DreamerV3ModelLoss
        losses = losses.apply(torch.squeeze)
        net = world_model.module
        with torch.no_grad():
            dyn = _kl(net.posterior, net.prior, unimix or 0.0).clamp_min(0.5).mean().float()
            bt = barlow_twins_loss(net.projection, net.embedding, redundancy_weight=5e-4)
            reward = _two_hot_nll(net.reward, sample["next", "reward"].squeeze(-1)).mean()
            target = 1.0 - sample["next", "terminated"].double()
            p = torch.sigmoid(net.cont.double())
            cont = -(target * p.log() + (1 - target) * (1 - p).log()).mean().float()
        torch.testing.assert_close(losses["loss_model_dynamic"], dyn)
        torch.testing.assert_close(losses["loss_model_representation"], 0.1 * dyn)
        assert loss.unimix == (unimix or 0.0)
        torch.testing.assert_close(losses["loss_model_barlow"], 0.05 * bt)
        torch.testing.assert_close(losses["loss_model_reward"], reward, rtol=1e-4, atol=1e-4)
        torch.testing.assert_close(losses["loss_model_continue"], cont)
        assert posterior["next", "projection"].requires_grad  # detach_output=False

    def test_free_bits_clip_after_sum_over_categoricals(self):
        world_model = _stub_world_model()
        net = world_model.module
        with torch.no_grad():
            net.prior.copy_(net.posterior + 0.01 * torch.randn_like(net.posterior))
        loss = BarlowTwinsWorldModelLoss(world_model, free_bits=1.0)
        losses, _ = loss(_stub_sample())
        # Each per-step KL summed over S is tiny, so everything is clipped to 1.
        assert losses["loss_model_dynamic"].item() == pytest.approx(1.0)
        losses["loss_model_dynamic"].backward()
        assert net.prior.grad.abs().max() == 0

    def test_stop_gradients(self):
        world_model = _stub_world_model()
        net = world_model.module
        loss = BarlowTwinsWorldModelLoss(world_model, free_bits=0.0)
        losses, _ = loss(_stub_sample())
        losses["loss_model_barlow"].backward(retain_graph=True)
        assert net.embedding.grad is None  # e_t is the detached target
        assert net.projection.grad.abs().sum() > 0
        net.zero_grad(set_to_none=True)
        losses["loss_model_dynamic"].backward(retain_graph=True)
        assert net.posterior.grad is None or net.posterior.grad.abs().sum() == 0
        assert net.prior.grad.abs().sum() > 0
        net.zero_grad(set_to_none=True)
        losses["loss_model_representation"].backward()
        assert net.prior.grad is None or net.prior.grad.abs().sum() == 0
        assert net.posterior.grad.abs().sum() > 0

    def test_input_not_modified(self):
        sample = _stub_sample()
        keys = set(sample.keys(True, True))
        reward = sample["next", "reward"].clone()
        BarlowTwinsWorldModelLoss(_stub_world_model())(sample)
        assert set(sample.keys(True, True)) == keys
        torch.testing.assert_close(sample["next", "reward"], reward)

    def test_zero_weights_keep_entries(self):
        loss = BarlowTwinsWorldModelLoss(_stub_world_model(), lambda_barlow=0.0, lambda_reward=0.0)
        losses, _ = loss(_stub_sample())
        assert losses["loss_model_barlow"].item() == 0 and losses["loss_model_reward"].item() == 0
        assert set(loss.out_keys) <= set(losses.keys())

    def test_real_world_model_gradient_flow(self):
        cfg = R2DreamerConfig(size="tiny")
        world_model = make_world_model(cfg, action_dim=2)
        loss = BarlowTwinsWorldModelLoss(world_model)
        losses, _ = loss(make_sample(cfg, action_dim=2, batch=2, length=4))
        losses["loss_model_barlow"].backward()
        encoder, rollout, projector = world_model[0], world_model[1], world_model[2]
        for name, module in (("encoder", encoder), ("rssm", rollout), ("projector", projector)):
            grads = [p.grad for p in module.parameters() if p.grad is not None]
            assert grads and sum(g.abs().sum() for g in grads) > 0, name

    def test_set_keys_nested(self):
        world_model = _stub_world_model()
        world_model.out_keys = [("next", "agent", k[-1]) for k in world_model.out_keys]
        world_model.in_keys = [("next", "obs", "rgb")]
        loss = BarlowTwinsWorldModelLoss(world_model)
        loss.set_keys(
            pixels=("obs", "rgb"),
            reward=("env", "r"),
            terminated=("env", "term"),
            **{
                k: ("agent", k)
                for k in [
                    "encoded_latents",
                    "projection",
                    "prior_logits",
                    "posterior_logits",
                    "reward_logits",
                    "continue_pred",
                ]
            },
        )
        sample = _stub_sample()
        nested = TensorDict(
            {
                ("next", "obs", "rgb"): sample["next", "pixels"],
                ("next", "env", "r"): sample["next", "reward"],
                ("next", "env", "term"): sample["next", "terminated"],
            },
            [B, T],
        )
        losses, _ = loss(nested)
        reference, _ = BarlowTwinsWorldModelLoss(_stub_world_model())(sample)
        torch.testing.assert_close(losses["loss_model_barlow"], reference["loss_model_barlow"])
        assert ("next", "obs", "rgb") in loss.in_keys

    def test_set_keys_round_trip_and_unknown(self):
        loss = BarlowTwinsWorldModelLoss(_stub_world_model())
        loss.set_keys(projection="k")
        assert loss.tensor_keys.projection == "k"
        loss.set_keys(projection=None)
        assert loss.tensor_keys.projection == "projection"
        with pytest.raises(ValueError):
            loss.set_keys(reco_pixels="x")

    def test_missing_key_names_writer(self):
        world_model = _stub_world_model()
        world_model.out_keys = [("next", "unused") if k[-1] == "projection" else k for k in world_model.out_keys]
        loss = BarlowTwinsWorldModelLoss(world_model)
        with pytest.raises(KeyError, match=r"'projection'.*projector"):
            loss(_stub_sample())

    def test_missing_sample_key(self):
        sample = _stub_sample()
        del sample["next", "terminated"]
        with pytest.raises(KeyError, match=r"'terminated'.*replay sample"):
            BarlowTwinsWorldModelLoss(_stub_world_model())(sample)

    def test_wrong_dtype_and_shape(self):
        sample = _stub_sample()
        sample["next", "terminated"] = sample["next", "terminated"].float()
        with pytest.raises(TypeError, match="terminated.*bool"):
            BarlowTwinsWorldModelLoss(_stub_world_model())(sample)
        sample = _stub_sample()
        sample["next", "reward"] = torch.zeros(B, T, 2)
        with pytest.raises(ValueError, match=r"reward must be \[B, T, 1\]"):
            BarlowTwinsWorldModelLoss(_stub_world_model())(sample)

    def test_projection_embedding_size_mismatch(self):
        cfg = R2DreamerConfig(size="tiny")
        world_model = make_world_model(cfg, action_dim=2)
        world_model[2].module.linear = nn.Linear(world_model[2].module.linear.in_features, 7, bias=False)
        with pytest.raises(ValueError, match="projector's output size"):
            BarlowTwinsWorldModelLoss(world_model)(make_sample(cfg, action_dim=2, batch=2, length=3))

    @pytest.mark.parametrize("kwargs", [{"lambda_barlow": -1}, {"unimix": 1.0}, {"free_bits": -0.1}, {"eps": 0}])
    def test_bad_arguments(self, kwargs):
        with pytest.raises(ValueError, match=next(iter(kwargs))):
            BarlowTwinsWorldModelLoss(_stub_world_model(), **kwargs)

    def test_two_hot_bins_are_torchrl_bins(self):
        loss = BarlowTwinsWorldModelLoss(_stub_world_model())
        torch.testing.assert_close(loss.reward_two_hot.bins, SymExpTwoHot(255).bins)
        assert loss.reward_two_hot.bins[127].item() == 0.0
        assert loss.reward_two_hot.bins[-1].item() == pytest.approx(math.expm1(20), rel=1e-5)

    def test_state_dict_round_trip(self):
        cfg = R2DreamerConfig(size="tiny")
        loss = BarlowTwinsWorldModelLoss(make_world_model(cfg, action_dim=2))
        other = BarlowTwinsWorldModelLoss(make_world_model(cfg, action_dim=2))
        other.load_state_dict(loss.state_dict())
        for a, b in zip(loss.parameters(), other.parameters()):
            torch.testing.assert_close(a, b)
