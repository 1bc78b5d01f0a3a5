from __future__ import annotations

import numpy as np
import pytest
import torch

from torchrl_r2.objectives.functional import barlow_twins_loss, barlow_twins_terms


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
