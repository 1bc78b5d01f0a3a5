from __future__ import annotations

import numpy as np
import pytest
import torch
from torchrl.objectives import categorical_kl_terms

from torchrl_r2.objectives.functional import (
    barlow_twins_loss,
    barlow_twins_terms,
    categorical_kl,
    info_nce_loss,
    info_nce_terms,
    kl_terms,
    prototype_cross_entropy,
    sinkhorn_knopp,
)


def _reference(projection: np.ndarray, target: np.ndarray, alpha: float, eps: float) -> float:
    """Barlow Twins written from eq:bt_loss in float64 numpy, element by element."""
    d = projection.shape[-1]
    k = projection.reshape(-1, d).astype(np.float64)
    e = target.reshape(-1, d).astype(np.float64)
    n = k.shape[0]
    k = (k - k.mean(0)) / (k.std(0, ddof=1) + eps)
    e = (e - e.mean(0)) / (e.std(0, ddof=1) + eps)
    total = 0.0
    for i in range(d):
        for j in range(d):
            c = float(np.dot(k[:, i], e[:, j]) / n)
            total += (1 - c) ** 2 if i == j else alpha * c**2
    return total


class TestBarlowTwinsLoss:
    @pytest.mark.parametrize("shape", [(32, 5), (4, 8, 6), (2, 3, 4, 3)])
    @pytest.mark.parametrize("alpha", [0.0, 5e-4, 0.3])
    def test_matches_formula(self, shape, alpha):
        gen = torch.Generator().manual_seed(0)
        projection = torch.randn(*shape, generator=gen)
        # Correlated target so that the diagonal term is not trivial.
        target = 0.7 * projection + 0.3 * torch.randn(*shape, generator=gen)
        got = barlow_twins_loss(projection, target, redundancy_weight=alpha)
        expected = _reference(projection.numpy(), target.numpy(), alpha, 1e-5)
        assert got.dtype == torch.float32
        assert got.item() == pytest.approx(expected, rel=1e-4, abs=1e-5)

    def test_eps_is_used(self):
        x = torch.randn(64, 4)
        y = torch.randn(64, 4)
        small = barlow_twins_loss(x, y, eps=1e-8).item()
        large = barlow_twins_loss(x, y, eps=10.0).item()
        assert small == pytest.approx(_reference(x.numpy(), y.numpy(), 5e-4, 1e-8), rel=1e-4)
        assert large == pytest.approx(_reference(x.numpy(), y.numpy(), 5e-4, 10.0), rel=1e-4)

    def test_terms(self):
        x = torch.randn(128, 6)
        y = torch.randn(128, 6)
        invariance, redundancy = barlow_twins_terms(x, y)
        assert torch.allclose(invariance + 0.2 * redundancy, barlow_twins_loss(x, y, redundancy_weight=0.2))
        assert invariance.shape == redundancy.shape == torch.Size([])

    def test_identical_views_have_near_zero_invariance(self):
        x = torch.randn(4096, 8)
        invariance, _ = barlow_twins_terms(x.double(), x.double(), eps=1e-12)
        # C_ii = (N - 1) / N for identical standardised views (unbiased std).
        assert invariance.item() == pytest.approx(8 * (1 / 4096) ** 2, rel=1e-2)

    def test_target_detached_by_default(self):
        projection = torch.randn(16, 4, requires_grad=True)
        target = torch.randn(16, 4, requires_grad=True)
        barlow_twins_loss(projection, target).backward()
        assert target.grad is None
        assert projection.grad is not None and projection.grad.abs().sum() > 0

    def test_target_gradient_when_not_detached(self):
        projection = torch.randn(16, 4, requires_grad=True)
        target = torch.randn(16, 4, requires_grad=True)
        barlow_twins_loss(projection, target, detach_target=False).backward()
        assert target.grad is not None and target.grad.abs().sum() > 0

    def test_gradient_matches_finite_difference(self):
        projection = torch.randn(12, 3, dtype=torch.float64, requires_grad=True)
        target = torch.randn(12, 3, dtype=torch.float64)
        # The loss computes in float32: compare with a coarse tolerance.
        assert torch.autograd.gradcheck(
            lambda p: barlow_twins_loss(p, target, redundancy_weight=0.1).double(),
            (projection,),
            eps=1e-3,
            atol=5e-3,
            rtol=5e-2,
        )

    def test_bfloat16_inputs_computed_in_float32(self):
        x = torch.randn(64, 8)
        y = torch.randn(64, 8)
        low = barlow_twins_loss(x.bfloat16(), y.bfloat16())
        assert low.dtype == torch.float32
        assert low.item() == pytest.approx(barlow_twins_loss(x, y).item(), rel=5e-2)

    def test_feature_mismatch_names_shapes(self):
        with pytest.raises(ValueError, match=r"\(4, 3\).*\(4, 5\)"):
            barlow_twins_loss(torch.randn(4, 3), torch.randn(4, 5))

    def test_sample_mismatch(self):
        with pytest.raises(ValueError, match="number of samples"):
            barlow_twins_loss(torch.randn(4, 3), torch.randn(5, 3))

    def test_needs_two_samples(self):
        with pytest.raises(ValueError, match="N >= 2"):
            barlow_twins_loss(torch.randn(1, 3), torch.randn(1, 3))

    def test_integer_input(self):
        with pytest.raises(TypeError, match="floating-point"):
            barlow_twins_loss(torch.ones(4, 3, dtype=torch.long), torch.ones(4, 3, dtype=torch.long))


def _info_nce_reference(projection: np.ndarray, target: np.ndarray) -> tuple[float, float]:
    """InfoNCE as the authors' code writes it (row max subtracted), float64, row by row."""
    k = projection.reshape(-1, projection.shape[-1]).astype(np.float64)
    e = target.reshape(-1, target.shape[-1]).astype(np.float64)
    total, hits = 0.0, 0
    for i in range(k.shape[0]):
        row = np.array([np.dot(k[i], e[j]) for j in range(e.shape[0])])
        row = row - row.max()
        total += -row[i] + np.log(np.exp(row).sum())
        hits += int(row.argmax() == i)
    return total / k.shape[0], hits / k.shape[0]


class TestInfoNCE:
    @pytest.mark.parametrize("shape", [(12, 5), (3, 4, 6)])
    def test_matches_formula(self, shape):
        gen = torch.Generator().manual_seed(0)
        projection = torch.randn(*shape, generator=gen)
        target = 0.8 * projection + 0.5 * torch.randn(*shape, generator=gen)
        loss, accuracy = info_nce_terms(projection, target)
        expected_loss, expected_accuracy = _info_nce_reference(projection.numpy(), target.numpy())
        assert loss.item() == pytest.approx(expected_loss, rel=1e-5)
        assert accuracy.item() == pytest.approx(expected_accuracy)
        assert info_nce_loss(projection, target).item() == pytest.approx(expected_loss, rel=1e-5)

    def test_no_temperature_or_normalisation(self):
        # Scaling the projection scales the logits: the loss changes (raw dot products).
        x, y = torch.randn(16, 4), torch.randn(16, 4)
        assert info_nce_loss(3 * x, y).item() != pytest.approx(info_nce_loss(x, y).item(), rel=1e-3)

    def test_target_detached(self):
        projection = torch.randn(8, 3, requires_grad=True)
        target = torch.randn(8, 3, requires_grad=True)
        info_nce_loss(projection, target).backward()
        assert target.grad is None and projection.grad.abs().sum() > 0
        info_nce_loss(projection, target, detach_target=False).backward()
        assert target.grad.abs().sum() > 0

    def test_gradient_matches_plain_cross_entropy(self):
        projection = torch.randn(10, 4, requires_grad=True)
        target = torch.randn(10, 4)
        info_nce_loss(projection, target).backward()
        reference = projection.detach().clone().requires_grad_()
        torch.nn.functional.cross_entropy(reference @ target.T, torch.arange(10)).backward()
        torch.testing.assert_close(projection.grad, reference.grad)

    def test_bfloat16_computed_in_float32(self):
        x = torch.randn(32, 8)
        assert info_nce_loss(x.bfloat16(), x.bfloat16()).dtype == torch.float32

    def test_mismatch_names_function(self):
        with pytest.raises(ValueError, match=r"info_nce_loss needs the same feature size.*\(4, 5\)"):
            info_nce_loss(torch.randn(4, 3), torch.randn(4, 5))


def _sinkhorn_reference(scores: np.ndarray, eps: float, iterations: int) -> np.ndarray:
    """Sinkhorn-Knopp in exp space with explicit loops, float64, samples in rows."""
    n, p = scores.shape
    q = np.exp(scores.astype(np.float64) / eps)
    q = q / q.sum()
    for _ in range(iterations):
        for j in range(p):
            q[:, j] = q[:, j] / q[:, j].sum() / p
        for i in range(n):
            q[i, :] = q[i, :] / q[i, :].sum() / n
    return q * n


class TestSinkhornKnopp:
    @pytest.mark.parametrize(("n", "p", "iterations"), [(12, 5, 3), (7, 9, 1), (20, 4, 10)])
    def test_matches_loop(self, n, p, iterations):
        scores = torch.nn.functional.normalize(torch.randn(n, p), dim=-1)
        got = sinkhorn_knopp(scores, eps=0.05, iterations=iterations)
        expected = _sinkhorn_reference(scores.numpy(), 0.05, iterations)
        np.testing.assert_allclose(got.numpy(), expected, rtol=1e-4, atol=1e-6)
        torch.testing.assert_close(got.sum(-1), torch.ones(n))

    def test_balances_prototypes(self):
        # Scores that all prefer prototype 0: the assignments still spread over the prototypes.
        scores = torch.zeros(64, 4)
        scores[:, 0] = 1.0
        scores += 0.01 * torch.randn(64, 4)
        q = sinkhorn_knopp(scores, iterations=50)
        torch.testing.assert_close(q.sum(0), torch.full((4,), 16.0), rtol=1e-3, atol=1e-3)

    def test_no_gradient(self):
        scores = torch.randn(6, 3, requires_grad=True)
        assert not sinkhorn_knopp(scores).requires_grad

    @pytest.mark.parametrize(
        ("kwargs", "message"),
        [
            ({"eps": 0.0}, "eps must be > 0"),
            ({"eps": float("nan")}, "eps must be > 0, got nan"),
            ({"iterations": 0}, "iterations must be >= 1"),
        ],
    )
    def test_bad_arguments(self, kwargs, message):
        with pytest.raises(ValueError, match=message):
            sinkhorn_knopp(torch.randn(3, 2), **kwargs)

    def test_needs_matrix(self):
        with pytest.raises(ValueError, match=r"\[N, P\].*\(2, 3, 4\)"):
            sinkhorn_knopp(torch.randn(2, 3, 4))


class TestPrototypeCrossEntropy:
    def test_matches_formula(self):
        gen = torch.Generator().manual_seed(0)
        scores = torch.randn(2, 3, 5, generator=gen)
        targets = torch.rand(2, 3, 5, generator=gen)
        targets = targets / targets.sum(-1, keepdim=True)
        got = prototype_cross_entropy(scores, targets, temperature=0.1)
        s, q = scores.reshape(-1, 5).double().numpy() / 0.1, targets.reshape(-1, 5).double().numpy()
        shifted = s - s.max(-1, keepdims=True)
        log_p = shifted - np.log(np.exp(shifted).sum(-1, keepdims=True))
        assert got.item() == pytest.approx(float(-(q * log_p).sum(-1).mean()), rel=1e-5)

    def test_targets_detached(self):
        scores = torch.randn(4, 3, requires_grad=True)
        targets = torch.rand(4, 3, requires_grad=True)
        prototype_cross_entropy(scores, targets).backward()
        assert targets.grad is None and scores.grad.abs().sum() > 0

    def test_shape_mismatch(self):
        with pytest.raises(ValueError, match=r"same shape.*\(4, 3\).*\(4, 2\)"):
            prototype_cross_entropy(torch.randn(4, 3), torch.rand(4, 2))

    def test_temperature_must_be_positive_and_finite(self):
        for temperature in (0.0, float("nan")):
            with pytest.raises(ValueError, match=f"temperature must be > 0, got {temperature}"):
                prototype_cross_entropy(torch.zeros(2, 3), torch.full((2, 3), 1 / 3), temperature=temperature)


def _categorical(logits: np.ndarray, unimix: float) -> np.ndarray:
    """(1 - u) softmax(l) + u / K over the last axis, float64."""
    exp = np.exp(logits - logits.max(-1, keepdims=True))
    return (1 - unimix) * exp / exp.sum(-1, keepdims=True) + unimix / logits.shape[-1]


def _kl_reference(p_logits: np.ndarray, q_logits: np.ndarray, unimix: float) -> np.ndarray:
    """sum over the S categoricals of sum_k p_k (log p_k - log q_k), float64: [..., S, K] -> [...]."""
    p = _categorical(p_logits.astype(np.float64), unimix)
    q = _categorical(q_logits.astype(np.float64), unimix)
    return (p * (np.log(p) - np.log(q))).sum((-1, -2))


def _kl_logits(seed: int = 0, shape=(4, 5, 6, 7), dtype=torch.float32):
    gen = torch.Generator().manual_seed(seed)
    return tuple(2 * torch.randn(*shape, generator=gen, dtype=dtype) for _ in range(2))


class TestKL:
    @pytest.mark.parametrize("unimix", [0.0, 0.01])
    def test_matches_closed_form(self, unimix):
        posterior, prior = _kl_logits()
        kl = _kl_reference(posterior.numpy(), prior.numpy(), unimix)  # (B, T)
        free_bits = float(np.median(kl))  # half of the steps clipped
        dynamics, representation = kl_terms(posterior, prior, free_bits=free_bits, unimix=unimix)
        expected = np.maximum(kl, free_bits).mean()
        assert dynamics.item() == pytest.approx(expected, rel=1e-5)
        assert representation.item() == pytest.approx(expected, rel=1e-5)
        np.testing.assert_allclose(categorical_kl(posterior, prior, unimix=unimix).numpy(), kl, rtol=1e-5)
        # The mixture changes the KL: the two settings are not interchangeable.
        other = _kl_reference(posterior.numpy(), prior.numpy(), 0.01 - unimix)
        assert not np.allclose(kl, other, rtol=1e-3)

    def test_unimix_matches_torchrl_kl(self):
        posterior, prior = _kl_logits(1)
        ours = kl_terms(posterior, prior, free_bits=1.0, unimix=0.01)
        theirs = categorical_kl_terms(posterior, prior, free_nats=1.0, unimix=0.01)
        for a, b in zip(ours, theirs):
            torch.testing.assert_close(a, b, rtol=1e-5, atol=0)

    def test_free_bits_clip_the_sum_over_categoricals(self):
        # Eight categoricals of KL 0.25 each: each is below free_bits = 1, their sum (2.0) is not.
        posterior = torch.zeros(2, 3, 8, 4)
        prior = torch.tensor([1.5, 0.0, 0.0, 0.0]).expand(2, 3, 8, 4).clone()
        prior[1] = posterior[1]  # the steps of sequence 1 have KL 0: clipped
        prior.requires_grad_(True)
        kl = _kl_reference(posterior.numpy(), prior.detach().numpy(), 0.0)
        assert np.all(kl[0] / 8 < 1) and np.all(kl[0] > 1) and np.all(kl[1] == 0)
        dynamics, _ = kl_terms(posterior, prior, free_bits=1.0)
        assert dynamics.item() == pytest.approx(np.maximum(kl, 1.0).mean(), rel=1e-6)
        dynamics.backward()
        assert prior.grad[1].abs().max() == 0 and prior.grad[0].abs().min() > 0  # no gradient where clipped

    def test_gradients_from_the_formula(self):
        # float64, per categorical: dL_dyn/dq = (softmax(q) - p) / N and
        # dL_rep/dl = p * (log p - log q - KL_s) / N, with KL_s that categorical's KL.
        posterior, prior = (x.requires_grad_(True) for x in _kl_logits(2, dtype=torch.float64))
        dynamics, representation = kl_terms(posterior, prior, free_bits=0.0)
        n = posterior.shape[0] * posterior.shape[1]
        p = torch.from_numpy(_categorical(posterior.detach().numpy(), 0.0))
        q = torch.from_numpy(_categorical(prior.detach().numpy(), 0.0))
        (grad_prior,) = torch.autograd.grad(dynamics, prior)
        torch.testing.assert_close(grad_prior, (q - p) / n)
        (grad_posterior,) = torch.autograd.grad(representation, posterior)
        kl_s = (p * (p.log() - q.log())).sum(-1, keepdim=True)
        torch.testing.assert_close(grad_posterior, p * (p.log() - q.log() - kl_s) / n)

    @pytest.mark.parametrize("unimix", [0.0, 0.01])
    def test_gradients_route_and_check(self, unimix):
        logits = _kl_logits(3, shape=(2, 2, 3, 4), dtype=torch.float64)
        posterior, prior = (x.requires_grad_(True) for x in logits)
        dynamics, representation = kl_terms(posterior, prior, free_bits=0.5, unimix=unimix)
        dynamics.backward(retain_graph=True)
        assert posterior.grad is None and prior.grad.abs().sum() > 0  # dynamics trains the prior only
        prior.grad = None
        representation.backward()
        assert prior.grad is None and posterior.grad.abs().sum() > 0  # representation: the posterior only
        # Each term's gradient with respect to the logits it trains, by finite differences.
        fixed_posterior, fixed_prior = posterior.detach(), prior.detach()
        options = {"free_bits": 0.0, "unimix": unimix}
        assert torch.autograd.gradcheck(lambda b: kl_terms(fixed_posterior, b, **options)[0], (prior,))
        assert torch.autograd.gradcheck(lambda a: kl_terms(a, fixed_prior, **options)[1], (posterior,))

    def test_raw_logits_stay_finite_where_softmax_underflows(self):
        posterior = torch.tensor([[[0.0, -200.0, 1.0]]], requires_grad=True)
        prior = torch.tensor([[[0.0, 3.0, -150.0]]], requires_grad=True)
        dynamics, representation = kl_terms(posterior, prior, free_bits=0.0)
        expected = _kl_reference(posterior.detach().numpy(), prior.detach().numpy(), 0.0).item()
        assert dynamics.item() == pytest.approx(expected, rel=1e-6)
        (dynamics + representation).backward()
        assert torch.isfinite(posterior.grad).all() and torch.isfinite(prior.grad).all()
        # TorchRL's log(softmax) turns the underflowed probability into 0 * -inf.
        assert torch.isnan(categorical_kl_terms(posterior, prior, free_nats=0.0, unimix=0.0)[0])

    def test_bad_inputs(self):
        with pytest.raises(ValueError, match=r"same shape \[\.\.\., S, K\]; got \(2, 3, 4\) and \(2, 3, 5\)"):
            kl_terms(torch.zeros(2, 3, 4), torch.zeros(2, 3, 5))
        with pytest.raises(ValueError, match="free_bits must be >= 0"):
            kl_terms(torch.zeros(2, 3, 4), torch.zeros(2, 3, 4), free_bits=-1.0)
