from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn

from torchrl_r2 import DreamerNets, R2DreamerConfig, make_sample
from torchrl_r2.modules import PrototypeHeads
from torchrl_r2.objectives import BarlowTwinsWorldModelLoss, DreamerProUpdater, DreamerProWorldModelLoss
from torchrl_r2.transforms import RandomShift

B, T, S, K, D, E, P, L, SHIFT, TAU = 2, 5, 2, 3, 4, 6, 7, 3, 2, 0.1
PIXELS = (3, 8, 8)


class _Encoder(nn.Module):
    def __init__(self):
        super().__init__()
        self.linear = nn.Linear(int(np.prod(PIXELS)), E)

    def forward(self, pixels):
        return self.linear(pixels.flatten(-3).float() / 255)


class _Latent(nn.Module):
    """Deterministic stand-in for the RSSM rollout: every output is a function of e_t."""

    def __init__(self):
        super().__init__()
        self.state, self.belief = nn.Linear(E, S * K), nn.Linear(E, D)
        self.prior, self.posterior = nn.Linear(E, S * K), nn.Linear(E, S * K)

    def forward(self, embedding):
        logits = (self.prior(embedding), self.posterior(embedding))
        return (
            torch.tanh(self.state(embedding)),
            torch.tanh(self.belief(embedding)),
            *(x.unflatten(-1, (S, K)) for x in logits),
        )


class _Heads(nn.Module):
    def __init__(self):
        super().__init__()
        self.reward, self.cont = nn.Linear(S * K + D, 255), nn.Linear(S * K + D, 1)

    def forward(self, state, belief):
        feature = torch.cat([state, belief], -1)
        return self.reward(feature), self.cont(feature)


def _parts(seed=0, pixels=("next", "pixels")):
    torch.manual_seed(seed)
    encoder, latent, heads = _Encoder(), _Latent(), _Heads()
    world_model = TensorDictSequential(
        TensorDictModule(encoder, [pixels], [("next", "encoded_latents")]),
        TensorDictModule(
            latent,
            [("next", "encoded_latents")],
            [("next", k) for k in ("state", "belief", "prior_logits", "posterior_logits")],
        ),
        TensorDictModule(
            heads, [("next", "state"), ("next", "belief")], [("next", "reward_logits"), ("next", "continue_pred")]
        ),
    )
    prototypes = PrototypeHeads(E, S * K + D, num_prototypes=P, prototype_dim=L)
    return world_model, encoder, latent, prototypes


def _sample():
    gen = torch.Generator().manual_seed(1)
    return TensorDict(
        {
            "next": {
                "pixels": torch.randint(0, 256, (B, T, *PIXELS), dtype=torch.uint8, generator=gen),
                "reward": torch.randn(B, T, 1, generator=gen),
                "terminated": torch.zeros(B, T, 1, dtype=torch.bool),
            }
        },
        [B, T],
    )


def _loss(world_model, encoder, prototypes, **kwargs):
    kwargs = {"shift": SHIFT, "temperature": TAU, **kwargs}
    loss = DreamerProWorldModelLoss(world_model, encoder, prototypes, **kwargs)
    updater = DreamerProUpdater(loss)
    # A seeded shift, so that the test can draw the same offsets.
    loss.augmentation = RandomShift(
        SHIFT, in_keys=[("next", "pixels")], same_across_time=True, generator=torch.Generator().manual_seed(5)
    )
    return loss, updater


def _shifted(pixels):
    """Replicate-pad and crop each sequence at one offset, drawn as RandomShift draws them."""
    generator = torch.Generator().manual_seed(5)
    offsets = torch.randint(0, 2 * SHIFT + 1, (pixels.shape[0], 1, 2), generator=generator)
    out = torch.empty_like(pixels)
    for b in range(pixels.shape[0]):
        dy, dx = offsets[b, 0].tolist()
        padded = F.pad(pixels[b].float(), (SHIFT,) * 4, mode="replicate")
        out[b] = padded[..., dy : dy + PIXELS[1], dx : dx + PIXELS[2]].to(pixels.dtype)
    return out


def _sinkhorn(scores, eps=0.05, iterations=3):
    """Sinkhorn-Knopp in exp space, float64 numpy, samples in rows."""
    q = np.exp(scores.astype(np.float64) / eps)
    q /= q.sum()
    for _ in range(iterations):
        q /= q.sum(0, keepdims=True) * q.shape[1]
        q /= q.sum(1, keepdims=True) * q.shape[0]
    return q * q.shape[0]


def _expected(sample, encoder, latent, prototypes, target_encoder, target_projection, *, frozen, warm_up=1):
    """swav, temporal and norm written from the formulas, with plain torch autograd."""
    views = _shifted(torch.cat([sample["next", "pixels"]] * 2))
    # (2B, T, E), (2B, T, F)
    embedding = encoder(views)
    state, belief, *_ = latent(embedding)
    feature = torch.cat([state, belief], -1)
    observation = prototypes.observation_projection(embedding)
    feat = prototypes.feature_projection(feature)
    with torch.no_grad():
        target = F.normalize(target_projection(target_encoder(views)), dim=-1)
    protos = F.normalize(prototypes.prototypes.detach() if frozen else prototypes.prototypes, dim=-1)

    def cos(x):
        return F.normalize(x, dim=-1)[:, warm_up:] @ protos.T

    def cross_entropy(scores, q):
        return -(q * (scores / TAU).log_softmax(-1)).sum(-1).mean()

    target_scores = cos(target).detach()
    q = [
        torch.as_tensor(_sinkhorn(half.reshape(-1, P).numpy()), dtype=torch.float32).reshape(half.shape)
        for half in target_scores.chunk(2)
    ]
    obs_scores = cos(observation)
    swav = 0.5 * cross_entropy(obs_scores[:B], q[1]) + 0.5 * cross_entropy(obs_scores[B:], q[0])
    temporal = cross_entropy(cos(feat), torch.cat(q))
    norm = ((observation.norm(dim=-1) - 1) ** 2).mean() + ((feat.norm(dim=-1) - 1) ** 2).mean()
    return swav, temporal, norm


class TestDreamerProWorldModelLoss:
    @pytest.mark.parametrize("frozen", [True, False])
    def test_matches_formulas_and_gradients(self, frozen):
        world_model, encoder, latent, prototypes = _parts()
        loss, _ = _loss(world_model, encoder, prototypes, freeze_prototypes_updates=1 if frozen else 0)
        target_encoder = copy.deepcopy(encoder)
        target_projection = copy.deepcopy(prototypes.observation_projection)
        with torch.no_grad():  # the online weights move away from the EMA target
            encoder.linear.weight.add_(0.3 * torch.randn_like(encoder.linear.weight))
            prototypes.observation_projection.weight.mul_(1.5)
        sample = _sample()
        losses, _ = loss(sample)
        swav, temporal, norm = _expected(
            sample, encoder, latent, prototypes, target_encoder, target_projection, frozen=frozen
        )
        torch.testing.assert_close(losses["loss_model_swav"], swav.reshape(1), rtol=1e-4, atol=1e-5)
        torch.testing.assert_close(losses["loss_model_temporal"], temporal.reshape(1), rtol=1e-4, atol=1e-5)
        torch.testing.assert_close(losses["loss_model_norm"], norm.reshape(1), rtol=1e-5, atol=1e-6)
        assert losses["prototypes_frozen"].item() == float(frozen)

        params = dict(world_model.named_parameters())
        params |= {f"heads.{k}": v for k, v in prototypes.named_parameters()}
        terms = ("loss_model_swav", "loss_model_temporal", "loss_model_norm")
        got = torch.autograd.grad(sum(losses[k] for k in terms).sum(), list(params.values()), allow_unused=True)
        want = torch.autograd.grad(swav + temporal + norm, list(params.values()), allow_unused=True)
        for name, a, b in zip(params, got, want):
            if b is None:
                assert a is None or a.abs().max() == 0, name
            else:
                torch.testing.assert_close(a, b, rtol=1e-3, atol=1e-6, msg=name)
        prototype_grad = got[list(params).index("heads.prototypes")]
        assert (prototype_grad.abs().max() == 0) if frozen else (prototype_grad.abs().max() > 0)

    def test_targets_carry_no_gradient(self):
        world_model, encoder, _, prototypes = _parts()
        loss, _ = _loss(world_model, encoder, prototypes)
        losses, _ = loss(_sample())
        sum(losses[k] for k in loss.representation_keys).backward()
        for name, target in loss.target_observation_encoder_params.items(True, True):
            assert not target.requires_grad and target.grad is None, name
        assert encoder.linear.weight.grad.abs().sum() > 0

    def test_prediction_terms_use_the_unaugmented_batch(self):
        world_model, encoder, _, prototypes = _parts()
        loss, _ = _loss(world_model, encoder, prototypes)
        sample = _sample()
        losses, posterior = loss(sample)
        reference = BarlowTwinsWorldModelLoss(world_model, lambda_barlow=0.0)
        expected, _ = reference(sample)
        for key in ("loss_model_reward", "loss_model_continue", "loss_model_dynamic"):
            torch.testing.assert_close(losses[key], expected[key])
        torch.testing.assert_close(posterior["next", "encoded_latents"], encoder(sample["next", "pixels"]))

    def test_views_are_shifted_per_sequence(self):
        world_model, encoder, _, prototypes = _parts()
        loss = DreamerProWorldModelLoss(world_model, encoder, prototypes, shift=3)
        DreamerProUpdater(loss)
        seen = []
        encoder.register_forward_hook(lambda module, args, out: seen.append(args[0]))
        loss(_sample())
        # Calls: the batch, the EMA target on the views, the online views.
        original, target_views, online_views = seen
        torch.testing.assert_close(target_views, online_views)
        assert online_views.shape == (2 * B, T, *PIXELS)
        assert not torch.equal(online_views[:B], online_views[B:])
        assert not torch.equal(online_views[:B], original)

    def test_state_dict_round_trip(self):
        world_model, encoder, _, prototypes = _parts()
        loss, updater = _loss(world_model, encoder, prototypes)
        with torch.no_grad():
            encoder.linear.weight.add_(1.0)
        updater.step()
        state = loss.state_dict()
        assert state["update_count"].item() == 1
        other_parts = _parts(seed=3)
        other = DreamerProWorldModelLoss(other_parts[0], other_parts[1], other_parts[3])
        DreamerProUpdater(other)
        other.load_state_dict(state)
        assert other.update_count.item() == 1
        for key, value in loss.target_observation_encoder_params.items(True, True):
            torch.testing.assert_close(other.target_observation_encoder_params[key], value)
        torch.testing.assert_close(other.heads.prototypes, prototypes.prototypes)

    def test_set_keys_rebuilds_views(self):
        world_model, encoder, _, prototypes = _parts(pixels=("next", "obs", "rgb"))
        loss = DreamerProWorldModelLoss(world_model, encoder, prototypes)
        DreamerProUpdater(loss)
        loss.set_keys(pixels=("obs", "rgb"))
        assert loss.augmentation.in_keys == [("next", "obs", "rgb")]
        sample = _sample()
        sample["next", "obs", "rgb"] = sample["next"].pop("pixels")
        losses, _ = loss(sample)
        assert torch.isfinite(losses["loss_model_swav"])

    def test_needs_more_steps_than_warm_up(self):
        world_model, encoder, _, prototypes = _parts()
        loss, _ = _loss(world_model, encoder, prototypes, warm_up=T)
        with pytest.raises(ValueError, match=f"T > warm_up = {T}"):
            loss(_sample())

    def test_encoder_must_belong_to_world_model(self):
        world_model, _, _, prototypes = _parts()
        with pytest.raises(ValueError, match="encoder must be the image encoder inside world_model"):
            DreamerProWorldModelLoss(world_model, _Encoder(), prototypes)
        with pytest.raises(TypeError, match="PrototypeHeads"):
            DreamerProWorldModelLoss(world_model, world_model[0].module, nn.Linear(2, 2))

    @pytest.mark.parametrize(
        ("kwargs", "message"),
        [
            ({"lambda_swav": -1.0}, "lambda_swav"),
            ({"shift": -1}, "shift"),
            ({"temperature": 0.0}, "temperature must be > 0"),
            ({"temperature": float("nan")}, "temperature must be finite, got nan"),
            ({"lambda_norm": float("inf")}, "lambda_norm must be finite, got inf"),
        ],
    )
    def test_bad_arguments(self, kwargs, message):
        world_model, encoder, _, prototypes = _parts()
        with pytest.raises(ValueError, match=message):
            DreamerProWorldModelLoss(world_model, encoder, prototypes, **kwargs)

    def test_tiny_world_model(self):
        cfg = R2DreamerConfig(size="tiny", method="dreamerpro")
        nets = DreamerNets(cfg, action_dim=2)
        loss = DreamerProWorldModelLoss(
            nets.world_model(), nets.encoder, nets.prototype_heads, freeze_prototypes_updates=0
        )
        DreamerProUpdater(loss)
        losses, _ = loss(make_sample(cfg, action_dim=2, batch=2, length=4))
        sum(losses[k] for k in loss.representation_keys).backward()
        for name in ("encoder", "prior", "posterior", "prototype_heads"):
            grads = [p.grad for p in getattr(nets, name).parameters() if p.grad is not None]
            assert grads and sum(g.abs().sum() for g in grads) > 0, name
        assert all(p.grad is None for p in nets.reward.parameters())


class TestDreamerProUpdater:
    def test_ema_prototype_norm_and_count(self):
        world_model, encoder, _, prototypes = _parts()
        loss = DreamerProWorldModelLoss(world_model, encoder, prototypes)
        updater = DreamerProUpdater(loss, tau=0.05)
        targets = loss.target_observation_encoder_params
        online = loss.observation_encoder_params
        with torch.no_grad():
            for value in online.values(True, True):
                value.add_(torch.randn_like(value))
            prototypes.prototypes.mul_(3.0)
        before = targets.clone()
        updater.step()
        for key, value in targets.items(True, True):
            expected = 0.95 * before[key] + 0.05 * online[key].detach()
            torch.testing.assert_close(value, expected, rtol=1e-6, atol=1e-7, msg=str(key))
        torch.testing.assert_close(prototypes.prototypes.norm(dim=-1), torch.ones(P))
        assert loss.update_count.item() == 1
        # The EMA covers exactly the encoder and the observation projection.
        assert set(targets.keys()) == {"encoder", "projection"}
        assert sum(v.numel() for v in targets.values(True, True)) == sum(
            p.numel() for p in [*encoder.parameters(), *prototypes.observation_projection.parameters()]
        )

    def test_freeze_ends_after_the_given_updates(self):
        world_model, encoder, _, prototypes = _parts()
        loss = DreamerProWorldModelLoss(world_model, encoder, prototypes, freeze_prototypes_updates=2)
        updater = DreamerProUpdater(loss)
        frozen = []
        for _ in range(3):
            frozen.append(loss(_sample())[0]["prototypes_frozen"].item())
            updater.step()
        assert frozen == [1.0, 1.0, 0.0]

    def test_needs_dreamer_pro_loss(self):
        with pytest.raises(TypeError, match="DreamerProWorldModelLoss"):
            DreamerProUpdater(BarlowTwinsWorldModelLoss(_parts()[0]))
