"""LaProp + AGC + warm-up against the maths of the ``torchrl_r2.optim`` docstring, in float64."""

from __future__ import annotations

import copy
import sys
from pathlib import Path

import pytest
import torch
from torchrl.trainers.algorithms import DreamerV3Optimizer

from torchrl_r2.optim import LaProp

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import op_count  # noqa: E402

LR, WARMUP, AGC, PMIN = 0.1, 10, 0.3, 1e-3
BETA1, BETA2, EPS = 0.9, 0.999, 1e-20


def _parameters(dtype=torch.float64) -> list[torch.nn.Parameter]:
    gen = torch.Generator().manual_seed(0)
    return [
        torch.nn.Parameter(torch.randn(4, 3, generator=gen, dtype=dtype)),  # norm ~3.5
        torch.nn.Parameter(torch.zeros(5, dtype=dtype)),  # norm 0: the clip uses PMIN
        torch.nn.Parameter(10 * torch.randn(2, 2, generator=gen, dtype=dtype)),  # large: never clipped here
    ]


def _gradients(step: int, dtype=torch.float64) -> list[torch.Tensor]:
    # Gradient norms around 1: the first tensor is clipped (limit 0.3 * |p| ~ 1) on some steps,
    # the second on all (limit 0.3 * 1e-3), the third on none (limit ~10).
    gen = torch.Generator().manual_seed(100 + step)
    return [
        torch.randn(4, 3, generator=gen, dtype=dtype) * (0.5 + step % 3),
        torch.randn(5, generator=gen, dtype=dtype),
        torch.randn(2, 2, generator=gen, dtype=dtype),
    ]


def _clip(gradient: torch.Tensor, parameter: torch.Tensor, agc: float = AGC) -> torch.Tensor:
    """g / max(1, |g| / (agc * max(|p|, pmin)))."""
    limit = agc * max(parameter.double().norm().item(), PMIN)
    return gradient.double() / max(1.0, gradient.double().norm().item() / limit)


class _Reference:
    """LaProp written from the description, one float64 tensor at a time."""

    def __init__(self, parameters):
        self.parameters = [p.detach().double().clone() for p in parameters]
        self.m = [torch.zeros_like(p) for p in self.parameters]
        self.v = [torch.zeros_like(p) for p in self.parameters]
        self.t, self.lr_average = 0, 0.0

    def step(self, gradients, lr):
        self.t += 1
        lr_t = lr * min(1.0, self.t / WARMUP)
        self.lr_average = BETA1 * self.lr_average + (1 - BETA1) * lr_t
        for i, (p, g) in enumerate(zip(self.parameters, gradients)):
            g = _clip(g, p)
            self.v[i] = BETA2 * self.v[i] + (1 - BETA2) * g * g
            denominator = (self.v[i] / (1 - BETA2**self.t)).sqrt() + EPS
            self.m[i] = BETA1 * self.m[i] + (1 - BETA1) * lr_t * g / denominator
            self.parameters[i] = p - (lr_t / self.lr_average) * self.m[i]


def _set(parameters, gradients):
    for p, g in zip(parameters, gradients):
        p.grad = g.to(p.dtype).clone()


def _laprop(parameters, **kwargs):
    return LaProp(parameters, lr=LR, warmup_steps=WARMUP, **kwargs)


class TestLaProp:
    # float32 rounds parameters of magnitude ~10 to ~1e-6.
    @pytest.mark.parametrize(("dtype", "atol"), [(torch.float64, 1e-14), (torch.float32, 2e-6)])
    def test_first_update_moves_every_parameter_by_lr_over_warmup(self, dtype, atol):
        parameters = _parameters(dtype)
        before = [p.detach().double().clone() for p in parameters]
        _set(parameters, _gradients(0))
        _laprop(parameters).step()
        for p, b, g in zip(parameters, before, _gradients(0)):
            # v = (1 - beta2) g^2, denom = |g|, m = (1 - beta1) (lr / W) g / |g|, L = (1 - beta1) lr / W:
            # each entry moves by lr / W against the sign of its (clipped) gradient.
            g = _clip(g, b)
            expected = b - (LR / WARMUP) * g / (g.abs() + EPS)
            torch.testing.assert_close(p.detach().double(), expected, rtol=0, atol=atol)
            torch.testing.assert_close(
                (p.detach().double() - b).abs(), torch.full_like(b, LR / WARMUP), rtol=0, atol=atol
            )

    def test_torchrl_first_update_is_a_no_op(self):
        # The difference this optimiser fixes: TorchRL's warm-up factor is (k - 1) / W.
        parameters = _parameters(torch.float32)
        before = [p.detach().clone() for p in parameters]
        _set(parameters, _gradients(0))
        DreamerV3Optimizer(parameters, lr=LR, warmup_steps=WARMUP).step()
        assert all(torch.equal(p.detach(), b) for p, b in zip(parameters, before))

    def test_steps_with_a_changing_lr_match_the_description(self):
        parameters = _parameters()
        optimizer, reference = _laprop(parameters), _Reference(parameters)
        lrs = [LR] * 4 + [LR / 3] * 4 + [2 * LR] * 6  # inside and after the warm-up
        for step, lr in enumerate(lrs):
            optimizer.param_groups[0]["lr"] = lr
            _set(parameters, _gradients(step))
            optimizer.step()
            reference.step(_gradients(step), lr)
            for ours, expected in zip(parameters, reference.parameters):
                torch.testing.assert_close(ours.detach(), expected, rtol=1e-12, atol=1e-14)
        assert optimizer.param_groups[0]["step"] == len(lrs)
        assert optimizer.param_groups[0]["lr_average"] == pytest.approx(reference.lr_average, rel=1e-15)

    def test_float32_parameters_follow_the_float64_description(self):
        parameters = _parameters(torch.float32)
        optimizer, reference = _laprop(parameters), _Reference(parameters)
        for step in range(12):
            _set(parameters, _gradients(step))
            optimizer.step()
            reference.step(_gradients(step), LR)
        for ours, expected in zip(parameters, reference.parameters):
            assert ours.dtype == torch.float32
            # Updates of about lr per step: float32 keeps them to ~1e-7 of the parameters.
            torch.testing.assert_close(ours.detach().double(), expected, rtol=0, atol=2e-5)

    @pytest.mark.parametrize("agc", [AGC, 0.0])
    def test_clipping_from_its_formula(self, agc):
        # After one update v = (1 - beta2) * g_c^2, with g_c the clipped gradient (agc = 0: not clipped).
        parameters = _parameters()
        _set(parameters, _gradients(1))
        optimizer = _laprop(parameters, agc=agc)
        optimizer.step()
        clipped = 0
        for p, b, g in zip(parameters, _parameters(), _gradients(1)):
            g_c = _clip(g, b, agc) if agc else g
            clipped += not torch.equal(g_c, g)
            expected = (1 - BETA2) * g_c * g_c
            torch.testing.assert_close(optimizer.state[p]["exp_avg_sq"], expected, rtol=1e-12, atol=0)
            torch.testing.assert_close(p.grad, g)  # the gradient itself is left alone
        assert clipped == (2 if agc else 0)  # the first two tensors are clipped, the third is not

    def test_parameters_without_gradient_are_skipped(self):
        parameters = _parameters()
        frozen = parameters[2].detach().clone()
        _set(parameters[:2], _gradients(0)[:2])
        optimizer = _laprop(parameters)
        optimizer.step()
        assert torch.equal(parameters[2].detach(), frozen) and parameters[2] not in optimizer.state

    def test_no_gradient_raises(self):
        with pytest.raises(RuntimeError, match="no parameter gradients"):
            _laprop(_parameters()).step()

    def test_state_dict_round_trip(self):
        parameters = _parameters()
        optimizer = _laprop(parameters)
        for step in range(3):
            _set(parameters, _gradients(step))
            optimizer.step()
        saved_parameters, saved_state = copy.deepcopy(parameters), copy.deepcopy(optimizer.state_dict())
        restored = _laprop(saved_parameters)
        restored.load_state_dict(saved_state)
        for step in range(3, 6):
            for group in (parameters, saved_parameters):
                _set(group, _gradients(step))
            optimizer.step()
            restored.step()
        assert all(torch.equal(a, b) for a, b in zip(parameters, saved_parameters))
        assert restored.param_groups[0]["lr_average"] == optimizer.param_groups[0]["lr_average"]

    def test_refuses_a_torchrl_optimizer_state(self):
        parameters = _parameters()
        _set(parameters, _gradients(0))
        torchrl = DreamerV3Optimizer(parameters, warmup_steps=0)
        torchrl.step()
        with pytest.raises(ValueError, match=r"not saved by LaProp.*optimizer='torchrl'"):
            _laprop(parameters).load_state_dict(torchrl.state_dict())

    def test_flat_step_matches_the_per_tensor_step(self):
        # One LaProp on its flat buffers, one made to take the per-tensor path (no buckets).
        flat_parameters, tensor_parameters = _parameters(torch.float32), _parameters(torch.float32)
        flat, per_tensor = _laprop(flat_parameters), _laprop(tensor_parameters)
        per_tensor._flat_bucket = lambda key, parameters: None
        for step in range(6):
            _set(flat_parameters, _gradients(step))
            _set(tensor_parameters, _gradients(step))
            flat.step()
            per_tensor.step()
        for a, b in zip(flat_parameters, tensor_parameters):
            torch.testing.assert_close(a.detach(), b.detach(), rtol=1e-6, atol=1e-7)  # float32 sums reordered
            torch.testing.assert_close(flat.state[a]["exp_avg"], per_tensor.state[b]["exp_avg"], rtol=1e-5, atol=1e-9)

    def test_parameters_and_moments_are_views_of_one_buffer(self):
        parameters = _parameters()
        optimizer = _laprop(parameters)
        bucket = next(iter(optimizer._flat.values()))
        _set(parameters, _gradients(0))
        optimizer.step()
        storages = {p.untyped_storage().data_ptr() for p in parameters}
        storages |= {
            optimizer.state[p][name].untyped_storage().data_ptr()
            for p in parameters
            for name in ("exp_avg", "exp_avg_sq")
        }
        assert len(storages) == 3 and bucket._weights.untyped_storage().data_ptr() in storages

    def test_a_replaced_parameter_is_updated_from_its_new_value(self):
        # ``module.to`` and friends replace ``.data``: the next step rebuilds the buffer from the new values.
        parameters, reference_parameters = _parameters(), _parameters()
        optimizer, reference = _laprop(parameters), _Reference(reference_parameters)
        for step in range(2):
            _set(parameters, _gradients(step))
            optimizer.step()
            reference.step(_gradients(step), LR)
        with torch.no_grad():
            parameters[0].data = parameters[0].data * 2
        reference.parameters[0] = reference.parameters[0] * 2
        _set(parameters, _gradients(2))
        optimizer.step()
        reference.step(_gradients(2), LR)
        for ours, expected in zip(parameters, reference.parameters):
            torch.testing.assert_close(ours.detach(), expected, rtol=1e-12, atol=1e-14)

    def test_a_lazy_parameter_gets_its_buffer_once_built(self):
        module = torch.nn.LazyLinear(2)
        optimizer = _laprop(module.parameters())
        module(torch.ones(3, 4)).sum().backward()
        optimizer.step()
        assert (
            optimizer._flat and module.weight.untyped_storage().data_ptr() == module.bias.untyped_storage().data_ptr()
        )

    def test_the_flat_step_launches_the_same_kernels_for_any_number_of_tensors(self):
        def kernels(count):
            gen = torch.Generator().manual_seed(0)
            parameters = [torch.nn.Parameter(torch.randn(3, generator=gen)) for _ in range(count)]
            optimizer = _laprop(parameters)
            for parameter in parameters:
                parameter.grad = torch.randn(3, generator=gen)
            optimizer.step()  # the first step also creates the moments
            with torch.profiler.profile() as prof:
                optimizer.step()
            return sum(1 for _ in op_count.leaf_kernels(prof.events()))

        assert kernels(40) == kernels(4)

    @pytest.mark.parametrize(
        ("kwargs", "message"),
        [
            ({"lr": 0.0}, "lr must be > 0"),
            ({"beta2": 1.0}, "beta2 must be < 1"),
            ({"warmup_steps": 1.5}, "warmup_steps must be an int"),
            ({"agc": -1.0}, "agc must be >= 0"),
        ],
    )
    def test_bad_arguments(self, kwargs, message):
        with pytest.raises((ValueError, TypeError), match=message):
            LaProp(_parameters(), **kwargs)
