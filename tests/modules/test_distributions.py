"""The straight-through estimators against their formulas (float64 references, fixed noise)."""

from __future__ import annotations

import math

import pytest
import torch
from torch.autograd.functional import jacobian

from torchrl_r2.config import STRAIGHT_THROUGH_ESTIMATORS
from torchrl_r2.modules.distributions import (
    STRAIGHT_THROUGH,
    MultiUnimixOneHotCategorical,
    UnimixOneHotCategorical,
    gumbel_noise,
    straight_through_gumbel,
    straight_through_probs,
    unimix_log_probs,
)

S, K = 3, 5
UNIMIX = 0.01


def _unimix(logits: torch.Tensor, unimix: float) -> torch.Tensor:
    """p = (1 - u) softmax(l) + u / K, written out in float64."""
    logits = logits.double()
    exp = (logits - logits.max(-1, keepdim=True).values).exp()
    return (1 - unimix) * exp / exp.sum(-1, keepdim=True) + unimix / logits.shape[-1]


def _softmax(x: torch.Tensor) -> torch.Tensor:
    exp = (x - x.max(-1, keepdim=True).values).exp()
    return exp / exp.sum(-1, keepdim=True)


def _inputs(seed: int = 0):
    generator = torch.Generator().manual_seed(seed)
    logits = torch.randn(S, K, generator=generator, dtype=torch.float64)
    uniform = torch.rand(S, K, generator=generator, dtype=torch.float64)
    return logits, -(-uniform.log()).log()


class TestGumbel:
    def test_value_is_the_one_hot_of_the_perturbed_argmax(self):
        logits, noise = _inputs()
        scores = _unimix(logits, UNIMIX).log() + noise
        top2 = scores.topk(2, -1).values
        assert (top2[:, 0] - top2[:, 1]).min() > 1e-3  # no near-tie: the argmax is the same in float32
        expected = torch.nn.functional.one_hot(scores.argmax(-1), K).float()
        sample = straight_through_gumbel(logits.float(), UNIMIX, noise.float())
        assert sample.dtype == torch.float32 and torch.equal(sample, expected)

    def test_gradient_is_the_jacobian_of_the_perturbed_softmax(self):
        logits, noise = _inputs()
        ours = jacobian(lambda x: straight_through_gumbel(x, UNIMIX, noise), logits)
        expected = jacobian(lambda x: _softmax(_unimix(x, UNIMIX).log() + noise), logits)
        torch.testing.assert_close(ours, expected)
        # Not the gradient of p (the "probs" estimator's).
        assert not torch.allclose(ours, jacobian(lambda x: _unimix(x, UNIMIX), logits), atol=1e-3)

    def test_unimix_enters_before_the_noise(self):
        # Class 1 has no mass without the mixture and 0.5 % with it: log p = (-0.005, -5.3).
        logits = torch.tensor([[0.0, -100.0]])
        noise = torch.tensor([[0.0, 6.0]])
        assert straight_through_gumbel(logits, 0.01, noise).tolist() == [[0.0, 1.0]]
        assert straight_through_gumbel(logits, 0.0, noise).tolist() == [[1.0, 0.0]]

    def test_raw_logits_without_unimix(self):
        logits, noise = _inputs(1)
        ours = jacobian(lambda x: straight_through_gumbel(x, 0.0, noise), logits)
        expected = jacobian(lambda x: _softmax(x - x.logsumexp(-1, keepdim=True) + noise), logits)
        torch.testing.assert_close(ours, expected)

    def test_noise_is_gumbel(self):
        torch.manual_seed(0)
        noise = gumbel_noise((400_000,))
        # Gumbel(0, 1): mean Euler-Mascheroni 0.5772, variance pi^2 / 6 (standard errors 0.002, 0.006).
        assert torch.isfinite(noise).all()
        assert abs(noise.mean().item() - 0.5772) < 0.01
        assert abs(noise.var().item() - math.pi**2 / 6) < 0.03


class TestProbs:
    def test_value_is_the_inverse_cdf_class(self):
        logits, _ = _inputs()
        uniform = torch.tensor([0.05, 0.5, 0.93], dtype=torch.float64)
        cdf = _unimix(logits, UNIMIX).cumsum(-1)
        assert (cdf - uniform[:, None]).abs().min() > 1e-3  # no uniform near a class boundary
        # The first class whose cumulative probability reaches the uniform.
        expected = torch.nn.functional.one_hot((cdf < uniform[:, None]).sum(-1), K).float()
        assert torch.equal(straight_through_probs(logits.float(), UNIMIX, uniform.float()), expected)

    def test_gradient_is_the_jacobian_of_p(self):
        logits, _ = _inputs()
        uniform = torch.rand(S, dtype=torch.float64, generator=torch.Generator().manual_seed(2))
        ours = jacobian(lambda x: straight_through_probs(x, UNIMIX, uniform), logits)
        torch.testing.assert_close(ours, jacobian(lambda x: _unimix(x, UNIMIX), logits))


class TestBothEstimators:
    @pytest.mark.parametrize("name", STRAIGHT_THROUGH_ESTIMATORS)
    def test_samples_follow_the_unimix_distribution(self, name):
        # 200k draws of one categorical; every frequency within 0.006 (about 4 standard errors).
        logits = torch.tensor([1.0, 0.0, -1.0, -30.0])
        torch.manual_seed(0)
        samples = STRAIGHT_THROUGH[name].sample(logits.expand(200_000, 1, 4), 0.2, None)
        assert torch.equal(samples.sum(-1), torch.ones(200_000, 1))
        frequency = samples.mean((0, 1)).double()
        # The mixture gives the last class 5 % (0.2 / 4); the logits alone give it ~0.
        torch.testing.assert_close(frequency, _unimix(logits, 0.2), rtol=0, atol=0.006)

    @pytest.mark.parametrize("name", STRAIGHT_THROUGH_ESTIMATORS)
    def test_dtype_and_shape(self, name):
        logits = torch.randn(2, 7, S, K).to(torch.bfloat16)
        noise = STRAIGHT_THROUGH[name].noise(logits.shape)
        sample = STRAIGHT_THROUGH[name].sample(logits, UNIMIX, noise)
        assert sample.dtype == torch.bfloat16 and sample.shape == logits.shape
        assert torch.equal(sample.sum(-1), torch.ones(2, 7, S, dtype=torch.bfloat16))

    def test_registry_names_are_the_config_names(self):
        assert tuple(STRAIGHT_THROUGH) == STRAIGHT_THROUGH_ESTIMATORS


def test_unimix_log_probs_are_finite_without_a_mixture():
    logits = torch.tensor([0.0, -200.0])
    assert unimix_log_probs(logits, 0.0).tolist() == pytest.approx([0.0, -200.0])
    assert torch.log(torch.softmax(logits, -1))[1] == -math.inf  # what log(softmax) would give
    torch.testing.assert_close(unimix_log_probs(logits, 0.01), torch.log(torch.tensor([0.995, 0.005])))


def _gumbel_draws(shape, seed: int) -> torch.Tensor:
    """The Gumbel noise ``gumbel_noise`` draws after ``torch.manual_seed(seed)``, written out."""
    torch.manual_seed(seed)
    uniform = torch.rand(shape).clamp_min(torch.finfo(torch.float32).tiny).double()
    return -(-uniform.log()).log()


class TestUnimixOneHotCategorical:
    def test_probabilities_log_prob_entropy_and_mode(self):
        logits, _ = _inputs()
        policy = UnimixOneHotCategorical(logits.float(), UNIMIX)
        p = _unimix(logits, UNIMIX)
        torch.testing.assert_close(policy.probs.double(), p)
        # log-probability of each one-hot action: log p of its class
        for action in range(K):
            one_hot = torch.nn.functional.one_hot(torch.full((S,), action), K).float()
            torch.testing.assert_close(policy.log_prob(one_hot).double(), p[:, action].log())
        torch.testing.assert_close(policy.entropy().double(), -(p * p.log()).sum(-1))
        assert torch.equal(policy.mode, torch.nn.functional.one_hot(p.argmax(-1), K).float())
        assert torch.equal(policy.deterministic_sample, policy.mode)
        assert policy.batch_shape == (S,) and policy.event_shape == (K,)

    def test_mode_carries_the_gradient_of_p(self):
        logits, _ = _inputs(3)
        ours = jacobian(lambda x: UnimixOneHotCategorical(x, UNIMIX).mode, logits)
        torch.testing.assert_close(ours, jacobian(lambda x: _unimix(x, UNIMIX), logits))

    def test_rsample_is_the_gumbel_straight_through_sample(self):
        logits, _ = _inputs(4)
        logits = logits.float().requires_grad_()
        noise = _gumbel_draws((S, K), seed=5)
        scores = _unimix(logits.detach(), UNIMIX).log() + noise
        expected = torch.nn.functional.one_hot(scores.argmax(-1), K).float()
        torch.manual_seed(5)
        sample = UnimixOneHotCategorical(logits, UNIMIX).rsample()
        assert sample.dtype == torch.float32 and torch.equal(sample.detach(), expected)
        # Gradient of sum(w * sample): that of softmax(log p + g), with the same noise.
        weights = torch.randn(S, K, generator=torch.Generator().manual_seed(6))
        (sample * weights).sum().backward()
        reference = logits.detach().double().requires_grad_()
        (_softmax(_unimix(reference, UNIMIX).log() + noise) * weights.double()).sum().backward()
        torch.testing.assert_close(logits.grad.double(), reference.grad, rtol=1e-5, atol=1e-6)

    def test_sample_has_no_graph_and_follows_p(self):
        logits = torch.tensor([1.0, 0.0, -1.0, -30.0], requires_grad=True)
        torch.manual_seed(0)
        samples = UnimixOneHotCategorical(logits.expand(100_000, 4), 0.2).sample()
        assert not samples.requires_grad and torch.equal(samples.sum(-1), torch.ones(100_000))
        torch.testing.assert_close(samples.mean(0).double(), _unimix(logits.detach(), 0.2), rtol=0, atol=0.008)

    def test_sample_shape(self):
        policy = UnimixOneHotCategorical(torch.zeros(2, K))
        assert policy.rsample((3,)).shape == (3, 2, K) and policy.sample((4, 1)).shape == (4, 1, 2, K)

    def test_bad_unimix(self):
        with pytest.raises(ValueError, match=r"unimix must be in \[0, 1\), got 1.0"):
            UnimixOneHotCategorical(torch.zeros(K), 1.0)


class TestMultiUnimixOneHotCategorical:
    sizes = (2, 3, 4)

    def test_sums_over_independent_sub_actions(self):
        logits = torch.randn(5, sum(self.sizes), generator=torch.Generator().manual_seed(0))
        policy = MultiUnimixOneHotCategorical(logits, self.sizes, UNIMIX)
        parts = [UnimixOneHotCategorical(part, UNIMIX) for part in logits.split(self.sizes, -1)]
        torch.manual_seed(1)
        action = policy.sample()
        pieces = action.split(self.sizes, -1)
        assert all(torch.equal(piece.sum(-1), torch.ones(5)) for piece in pieces)
        torch.testing.assert_close(policy.log_prob(action), sum(q.log_prob(a) for q, a in zip(parts, pieces)))
        torch.testing.assert_close(policy.entropy(), sum(q.entropy() for q in parts))
        assert torch.equal(policy.mode, torch.cat([q.mode for q in parts], -1))
        # Independent: the joint probability of an action is the product over the sub-actions.
        p = [_unimix(part, UNIMIX) for part in logits.split(self.sizes, -1)]
        joint = p[0][:, 1] * p[1][:, 2] * p[2][:, 0]
        action = torch.cat(
            [torch.nn.functional.one_hot(torch.full((5,), c), n).float() for c, n in zip((1, 2, 0), self.sizes)], -1
        )
        torch.testing.assert_close(policy.log_prob(action).double(), joint.log())

    def test_rsample_gradient_reaches_every_sub_action(self):
        logits = torch.randn(3, sum(self.sizes), requires_grad=True)
        sample = MultiUnimixOneHotCategorical(logits, self.sizes).rsample()
        (sample * torch.randn_like(sample)).sum().backward()
        assert all(part.abs().sum() > 0 for part in logits.grad.split(self.sizes, -1))

    def test_logit_count_must_match_the_sizes(self):
        with pytest.raises(ValueError, match=r"sum\(sizes\) = 9 logits .*got shape \[3, 8\]"):
            MultiUnimixOneHotCategorical(torch.zeros(3, 8), self.sizes)
