"""RMSNorm on CPU (hand-written backward) against the formula in float64, and the module swap."""

import pytest
import torch
import torch.nn.functional as F
from torchrl.modules import DreamerV3ImageEncoder, DreamerV3MLP
from torchrl.modules.models import model_based

from torchrl_r2 import R2DreamerConfig
from torchrl_r2.cells import get_cell, set_cell
from torchrl_r2.modules.rms_norm import ChannelRMSNorm, RMSNorm, fuse_norm_activations, rms_norm, use_fast_rms_norm
from torchrl_r2.nets import DreamerNets
from torchrl_r2.regional_compile import compile_cell

EPS = 1e-4


def _formula(x: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """y = x / sqrt(mean(x^2) + eps) * w, in float64."""
    x, w = x.double(), w.double()
    return x / torch.sqrt((x * x).mean(-1, keepdim=True) + EPS) * w


def _inputs(shape, dtype=torch.float32, seed=0):
    generator = torch.Generator().manual_seed(seed)
    x = torch.randn(shape, generator=generator).to(dtype).requires_grad_()
    w = (0.5 + torch.rand(shape[-1], generator=generator)).requires_grad_()
    g = torch.randn(shape, generator=generator).to(dtype)
    return x, w, g


@pytest.mark.parametrize("shape", [(7, 16), (3, 5, 24), (2, 4, 4, 3)])
def test_values_and_gradients_match_the_formula_in_float64(shape):
    x, w, g = _inputs(shape)
    y = rms_norm(x, w, EPS)
    grad_x, grad_w = torch.autograd.grad(y, (x, w), g)
    x64, w64 = x.detach().double().requires_grad_(), w.detach().double().requires_grad_()
    y64 = _formula(x64, w64)
    want_x, want_w = torch.autograd.grad(y64, (x64, w64), g.double())
    assert y.dtype == torch.float32
    torch.testing.assert_close(y.double(), y64, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(grad_x.double(), want_x, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(grad_w.double(), want_w, rtol=1e-4, atol=1e-5)


def test_float64_input_is_normalised_in_float32_as_torchrl_does():
    x = torch.randn(4, 6, dtype=torch.float64)
    w = 0.5 + torch.rand(6, dtype=torch.float64)
    y = rms_norm(x, w, EPS)
    assert y.dtype == torch.float64
    torch.testing.assert_close(y, F.rms_norm(x.float(), (6,), w.float(), EPS).double(), rtol=1e-6, atol=1e-6)


def test_bfloat16_input_computes_in_float32_and_returns_bfloat16():
    x, w, g = _inputs((64, 32), torch.bfloat16)
    y = rms_norm(x, w, EPS)
    y.backward(g)
    assert y.dtype == x.grad.dtype == torch.bfloat16 and w.grad.dtype == torch.float32
    reference = F.rms_norm(x.detach().float(), (32,), w.detach(), EPS).to(torch.bfloat16)
    # one bf16 ulp at most (the float32 values differ by rounding before the cast)
    torch.testing.assert_close(y.float(), reference.float(), rtol=8e-3, atol=1e-3)


def test_only_requested_gradients_and_no_graph_without_grad():
    x, w, g = _inputs((5, 8))
    (grad_w,) = torch.autograd.grad(rms_norm(x.detach(), w, EPS), (w,), g)
    assert grad_w.shape == (8,)
    with torch.no_grad():
        y = rms_norm(x, w, EPS)
    assert y.grad_fn is None and not y.requires_grad


def test_under_autocast_the_norm_stays_float32_inside():
    x, w, _ = _inputs((16, 32))
    with torch.autocast("cpu", dtype=torch.bfloat16):
        y = rms_norm(x, w, EPS)
    assert y.dtype == torch.float32
    torch.testing.assert_close(y, F.rms_norm(x, (32,), w, EPS), rtol=1e-5, atol=1e-6)


def test_channel_norm_over_channels_last_maps_keeps_the_layout():
    x = torch.randn(2, 3, 4, 5).to(memory_format=torch.channels_last)
    norm = ChannelRMSNorm(3, EPS)
    with torch.no_grad():
        norm.weight.copy_(torch.tensor([0.5, 1.0, 2.0]))
    y = norm(x)
    expected = _formula(x.movedim(1, -1), norm.weight).movedim(-1, 1)
    torch.testing.assert_close(y.double(), expected, rtol=1e-5, atol=1e-6)
    assert y.is_contiguous(memory_format=torch.channels_last)


def test_swap_keeps_the_parameters_and_the_outputs():
    torch.manual_seed(0)
    mlp = DreamerV3MLP(6, 3, num_cells=16, depth=2)
    encoder = DreamerV3ImageEncoder(in_channels=3, depth=4, mults=(1, 2), kernel_size=3)
    for module, x in [(mlp, torch.randn(4, 6)), (encoder, torch.randn(2, 3, 16, 16))]:
        with torch.no_grad():
            for p in module.parameters():
                p.add_(0.1 * torch.randn_like(p))  # norm scales away from 1
        before = module(x)
        params = dict(module.named_parameters())
        swapped = use_fast_rms_norm(module)
        assert swapped > 0
        assert dict(module.named_parameters()).keys() == params.keys()
        assert all(p is params[name] for name, p in module.named_parameters())
        assert not any(
            isinstance(m, (model_based._DreamerV3RMSNorm, model_based._DreamerV3ChannelRMSNorm))
            for m in module.modules()
        )
        torch.testing.assert_close(module(x), before, rtol=1e-5, atol=1e-5)


def test_dreamer_nets_hold_only_our_norms():
    nets = DreamerNets(R2DreamerConfig(size="tiny"), 2, (3, 64, 64))
    kinds = {type(m) for m in nets.modules() if type(m).__name__.endswith("Norm")}
    assert kinds <= {RMSNorm, ChannelRMSNorm}, kinds
    assert RMSNorm in kinds and ChannelRMSNorm in kinds


def _encoder_pair():
    torch.manual_seed(0)
    config = R2DreamerConfig(size="tiny")
    return DreamerNets(config, 2, (3, 16, 16)).encoder, torch.randint(0, 256, (2, 3, 3, 16, 16), dtype=torch.uint8)


def test_fuse_norm_activations_keeps_values_and_state_dict():
    encoder, image = _encoder_pair()
    with torch.no_grad():
        for p in encoder.parameters():
            p.add_(0.1 * torch.randn_like(p))
    before, keys = encoder(image), list(encoder.state_dict())
    fused = fuse_norm_activations(encoder)
    assert len(fused) == 4 and all(isinstance(norm.activation, torch.nn.SiLU) for norm in fused)
    assert not any(type(m) is torch.nn.SiLU for m in encoder.layers)  # moved into the norms
    assert list(encoder.state_dict()) == keys
    torch.testing.assert_close(encoder(image), before, rtol=0, atol=0)
    assert fuse_norm_activations(encoder) == []  # nothing left to fuse


def _norm_cell_case(batch, channels, size):
    """A fused norm-SiLU (scales away from 1), a channels_last input and its eager output and input gradient."""
    torch._dynamo.reset()
    norm = ChannelRMSNorm(channels, activation=torch.nn.SiLU())
    with torch.no_grad():
        norm.weight.add_(torch.linspace(-0.3, 0.3, channels))
    generator = torch.Generator().manual_seed(batch * 100 + channels * 10 + size)
    x = (
        torch.randn(batch, channels, size, size, generator=generator)
        .contiguous(memory_format=torch.channels_last)
        .requires_grad_()
    )
    expected = norm(x)
    (grad_expected,) = torch.autograd.grad(expected.square().sum(), x)
    return norm, x, expected, grad_expected


def test_norm_cell_runs_with_gradients_only():
    from torch._dynamo.testing import CompileCounterWithBackend

    norm, x, expected, grad_expected = _norm_cell_case(3, 4, 5)
    with torch.no_grad():  # eager on one frame: another batch size may round differently
        expected_single = norm(x[:1])
    counter = CompileCounterWithBackend("aot_eager")
    compile_cell(norm, backend=counter, dynamic=False, fullgraph=True)
    got = norm(x)
    (grad_got,) = torch.autograd.grad(got.square().sum(), x)
    assert counter.frame_count == 1
    torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(grad_got, grad_expected, rtol=1e-5, atol=1e-5)
    with torch.no_grad():  # acting: eager, whatever the batch
        torch.testing.assert_close(norm(x[:1]), expected_single, rtol=0, atol=0)
    assert counter.frame_count == 1
    set_cell(norm, "normalise", None)
    assert get_cell(norm, "normalise") is None


@pytest.mark.slow
def test_inductor_norm_cell_matches_eager():
    """Inductor's fused norm-SiLU cell against the eager norm, values and gradients (seconds to compile)."""
    norm, x, expected, grad_expected = _norm_cell_case(6, 8, 7)
    compile_cell(norm, dynamic=False)
    got = norm(x)
    (grad_got,) = torch.autograd.grad(got.square().sum(), x)
    torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(grad_got, grad_expected, rtol=1e-4, atol=1e-5)
