from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from torchrl_r2.modules import ReferenceImageEncoder

# A 16x16 image through 2 stages of widths 4 and 8 gives an 8 x 4 x 4 = 128 embedding.
SMALL = dict(depth=4, mults=(1, 2))


def _independent_forward(encoder: ReferenceImageEncoder, image: torch.Tensor) -> torch.Tensor:
    """The reference encoder in plain NCHW ops: SAME conv, 2x2 max pool, channel RMSNorm, SiLU."""
    convs = [m for m in encoder.modules() if isinstance(m, torch.nn.Conv2d)]
    scales = [m.weight for m in encoder.modules() if type(m).__name__ == "ChannelRMSNorm"]
    hidden = image.float() / 255.0 - 0.5
    for conv, scale in zip(convs, scales):
        hidden = F.max_pool2d(F.conv2d(hidden, conv.weight, conv.bias, padding=conv.kernel_size[0] // 2), 2)
        rms = hidden.pow(2).mean(1, keepdim=True).add(1e-4).sqrt()
        hidden = F.silu(hidden / rms * scale.view(-1, 1, 1))
    return hidden.flatten(1)


class TestReferenceImageEncoder:
    @pytest.mark.parametrize("batch", [(), (2,), (2, 3)])
    def test_output_shape_for_leading_dims(self, batch):
        encoder = ReferenceImageEncoder(**SMALL)
        image = torch.randint(0, 256, (*batch, 3, 16, 16), dtype=torch.uint8)
        assert encoder(image).shape == (*batch, 128)
        assert encoder.output_features((3, 16, 16)) == 128

    def test_default_embedding_size(self):
        encoder = ReferenceImageEncoder()
        assert encoder.output_features((3, 64, 64)) == 1024
        assert encoder(torch.zeros(1, 3, 64, 64, dtype=torch.uint8)).shape == (1, 1024)

    def test_matches_independent_computation(self):
        torch.manual_seed(0)
        encoder = ReferenceImageEncoder(**SMALL)
        # random norm scales and biases, so that their placement matters
        for name, param in encoder.named_parameters():
            if param.dim() == 1:
                param.data.uniform_(0.5, 1.5)
        image = torch.randint(0, 256, (5, 3, 16, 16), dtype=torch.uint8)
        torch.testing.assert_close(encoder(image), _independent_forward(encoder, image), rtol=1e-5, atol=1e-5)

    def test_uint8_and_float_inputs_agree(self):
        encoder = ReferenceImageEncoder(**SMALL)
        image = torch.randint(0, 256, (2, 4, 3, 16, 16), dtype=torch.uint8)
        torch.testing.assert_close(encoder(image), encoder(image.float() / 255.0), rtol=0, atol=0)

    def test_hwc_stored_frames_give_the_same_embedding(self):
        encoder = ReferenceImageEncoder(**SMALL)
        frames = torch.randint(0, 256, (2, 3, 16, 16, 3), dtype=torch.uint8)
        torch.testing.assert_close(
            encoder(frames.permute(0, 1, 4, 2, 3)),
            encoder(frames.permute(0, 1, 4, 2, 3).contiguous()),
        )

    def test_parameter_count(self):
        # per stage: conv (in * 25 + 1) * out + norm out; 2,464 + 38,496 + 76,928 + 102,528
        encoder = ReferenceImageEncoder()
        assert sum(p.numel() for p in encoder.parameters()) == 220_416

    def test_init_statistics(self):
        torch.manual_seed(0)
        encoder = ReferenceImageEncoder()
        for name, param in encoder.named_parameters():
            if param.dim() == 4:
                fan_in = param.shape[1] * param.shape[2] * param.shape[3]
                # 1.1368 cancels the std 0.8796 of a unit normal truncated at +-2 std
                std = 1.1368 / math.sqrt(fan_in)
                assert param.std().item() == pytest.approx(1.0 / math.sqrt(fan_in), rel=0.05), name
                assert param.mean().abs().item() < 0.1 * std, name
                assert param.abs().max().item() <= 2 * std, name
            elif name.endswith("bias"):
                assert torch.all(param == 0), name
            else:
                assert torch.all(param == 1), name

    def test_gradients_reach_all_parameters(self):
        encoder = ReferenceImageEncoder(**SMALL)
        image = torch.rand(2, 3, 3, 16, 16, requires_grad=True)
        encoder(image).square().sum().backward()
        for name, param in encoder.named_parameters():
            assert param.grad is not None and param.grad.abs().sum() > 0, name
            assert torch.isfinite(param.grad).all(), name
        assert image.grad is not None and image.grad.abs().sum() > 0

    @pytest.mark.parametrize(
        "kwargs, match",
        [
            (dict(kernel_size=4), "kernel_size must be a positive odd int, got 4"),
            (dict(kernel_size=0), "kernel_size must be a positive odd int, got 0"),
            (dict(mults=()), "mults must hold at least one stage"),
            (dict(mults=(2, 0)), "every entry of mults must be a positive int, got 0"),
            (dict(depth=0), "depth must be a positive int, got 0"),
            (dict(in_channels=0), "in_channels must be a positive int, got 0"),
            (dict(norm_eps=0.0), "norm_eps must be > 0"),
        ],
    )
    def test_bad_arguments(self, kwargs, match):
        with pytest.raises(ValueError, match=match):
            ReferenceImageEncoder(**kwargs)

    @pytest.mark.parametrize(
        "shape, match",
        [
            ((2, 1, 16, 16), r"image must have shape \(\*batch, 3, H, W\), got \(2, 1, 16, 16\)"),
            ((16, 16), r"image must have shape \(\*batch, 3, H, W\), got \(16, 16\)"),
            ((2, 3, 18, 16), r"divisible by 2 \*\* len\(mults\) = 4, got 18x16"),
        ],
    )
    def test_bad_input_shapes(self, shape, match):
        encoder = ReferenceImageEncoder(**SMALL)
        with pytest.raises(ValueError, match=match):
            encoder(torch.zeros(shape, dtype=torch.uint8))

    def test_bad_output_features_shapes(self):
        encoder = ReferenceImageEncoder(**SMALL)
        with pytest.raises(ValueError, match=r"image_shape must be \(C, H, W\), got \(16, 16\)"):
            encoder.output_features((16, 16))
        with pytest.raises(ValueError, match="C = in_channels = 3, got"):
            encoder.output_features((1, 16, 16))
        with pytest.raises(ValueError, match="got 16x10"):
            encoder.output_features((3, 16, 10))

    def test_state_dict_round_trip(self):
        encoder, copy = ReferenceImageEncoder(**SMALL), ReferenceImageEncoder(**SMALL)
        copy.load_state_dict(encoder.state_dict())
        image = torch.randint(0, 256, (2, 3, 16, 16), dtype=torch.uint8)
        torch.testing.assert_close(copy(image), encoder(image))
