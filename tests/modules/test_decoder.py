from __future__ import annotations

import math
import re

import pytest
import torch
import torch.nn.functional as F
from tensordict import TensorDict
from torch import nn
from torchrl.objectives import DreamerV3ModelLoss

from torchrl_r2.modules import ReferenceImageDecoder

# state S*K = 12, belief D = 16 (4 blocks); 16x16 image from a 4x4 start map of 8 channels.
STATE, BELIEF = 12, 16
SMALL = dict(image_shape=(3, 16, 16), depth=4, mults=(1, 2), units=6, num_blocks=4)


def _channel_rms_norm(x: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    return x / x.pow(2).mean(1, keepdim=True).add(1e-4).sqrt() * scale.view(-1, 1, 1)


def _independent_forward(decoder: ReferenceImageDecoder, state: torch.Tensor, belief: torch.Tensor) -> torch.Tensor:
    """The reference decoder in plain ops: a loop over blocks, explicit upsampling, NCHW convs."""
    params = dict(decoder.named_parameters())
    channels, height, width = decoder.start_shape
    blocks = decoder.num_blocks
    block_weight = params["belief_projection.weight"]  # (O/G, I/G, G)
    block_in = BELIEF // blocks
    # block g maps belief[:, g-th slice] to a (h, w, C/G) tile that becomes channel group g
    tiles = [
        F.linear(belief[:, g * block_in : (g + 1) * block_in], block_weight[:, :, g]).view(
            -1, height, width, channels // blocks
        )
        for g in range(blocks)
    ]
    bias = params["belief_projection.bias"].view(blocks, height, width, channels // blocks)
    from_belief = torch.cat([tile + bias[g] for g, tile in enumerate(tiles)], -1).permute(0, 3, 1, 2)
    hidden = F.linear(state, params["state_projection.0.weight"], params["state_projection.0.bias"])
    hidden = hidden / hidden.pow(2).mean(-1, keepdim=True).add(1e-4).sqrt() * params["state_projection.1.weight"]
    hidden = F.linear(F.silu(hidden), params["state_projection.3.weight"], params["state_projection.3.bias"])
    from_state = hidden.view(-1, height, width, channels).permute(0, 3, 1, 2)
    hidden = F.silu(_channel_rms_norm(from_belief + from_state, params["start_norm.weight"]))
    convs = [m for m in decoder.layers if isinstance(m, nn.Conv2d)]
    scales = [m.weight for m in decoder.layers if type(m).__name__ == "ChannelRMSNorm"]
    for index, conv in enumerate(convs):
        hidden = F.interpolate(hidden, scale_factor=2, mode="nearest")
        hidden = F.conv2d(hidden, conv.weight, conv.bias, padding=conv.kernel_size[0] // 2)
        hidden = F.silu(_channel_rms_norm(hidden, scales[index])) if index < len(scales) else torch.sigmoid(hidden)
    return hidden


class _StubWorldModel(nn.Module):
    """The stub of TorchRL's ``DreamerV3ModelLoss`` docstring, reconstructing with our decoder."""

    def __init__(self, decoder: nn.Module):
        super().__init__()
        self.head = nn.Linear(STATE + BELIEF, 4 * 4)
        self.reward_head = nn.Linear(STATE + BELIEF, 16)
        self.decoder = decoder

    def forward(self, td: TensorDict) -> TensorDict:
        batch, time = td.shape
        features = torch.cat([td["state"], td["belief"]], dim=-1)
        logits = self.head(features).view(batch, time, 4, 4)
        td.set(("next", "prior_logits"), logits)
        td.set(("next", "posterior_logits"), logits)
        td.set(("next", "reco_pixels"), self.decoder(td["state"], td["belief"]))
        td.set(("next", "reward_logits"), self.reward_head(features))
        td.set(("next", "reward"), torch.zeros(batch, time, 1))
        return td


class TestReferenceImageDecoder:
    @pytest.mark.parametrize("batch", [(), (2,), (2, 3)])
    def test_output_shape_and_range(self, batch):
        decoder = ReferenceImageDecoder(STATE, BELIEF, **SMALL)
        image = decoder(torch.randn(*batch, STATE), torch.randn(*batch, BELIEF))
        assert image.shape == (*batch, 3, 16, 16)
        assert image.is_contiguous()
        assert ((image > 0) & (image < 1)).all()

    @pytest.mark.parametrize("kernel_size", [1, 3, 5, 7])
    def test_matches_independent_computation(self, kernel_size):
        torch.manual_seed(0)
        decoder = ReferenceImageDecoder(STATE, BELIEF, **{**SMALL, "kernel_size": kernel_size})
        # random biases and norm scales, so that their placement matters
        for param in decoder.parameters():
            if param.dim() == 1:
                param.data.uniform_(0.5, 1.5)
        state, belief = torch.randn(5, STATE), torch.randn(5, BELIEF)
        expected = _independent_forward(decoder, state, belief)
        torch.testing.assert_close(decoder(state, belief), expected, rtol=1e-5, atol=1e-5)

    def test_parameter_count_12m(self):
        # block-linear 263,168 + state MLP 788,480 + start norm 64
        # + stages 102,528 + 76,896 + 38,464
        # + output conv 2,403 = 1,272,003 (the reference reports 1.27 M)
        decoder = ReferenceImageDecoder(state_dim=512, belief_dim=2048, depth=16, units=256)
        assert sum(p.numel() for p in decoder.parameters()) == 1_272_003

    def test_init_statistics(self):
        torch.manual_seed(0)
        decoder = ReferenceImageDecoder(state_dim=64, belief_dim=512, depth=8, units=64)
        for name, param in decoder.named_parameters():
            if param.dim() >= 2:
                # torch's fan-in; the block-linear weight (O/G, I/G, G) has fan-in D, not D / G
                fan_in = param[0].numel()
                if name == "belief_projection.weight":
                    assert fan_in == 512
                std = 1.1368 / math.sqrt(fan_in)
                assert param.std().item() == pytest.approx(1.0 / math.sqrt(fan_in), rel=0.1), name
                assert param.abs().max().item() <= 2 * std, name
            elif name.endswith("bias"):
                assert torch.all(param == 0), name
            else:
                assert torch.all(param == 1), name

    def test_gradients_reach_all_parameters(self):
        decoder = ReferenceImageDecoder(STATE, BELIEF, **SMALL)
        state = torch.randn(2, 3, STATE, requires_grad=True)
        belief = torch.randn(2, 3, BELIEF, requires_grad=True)
        decoder(state, belief).square().sum().backward()
        for name, param in decoder.named_parameters():
            assert param.grad is not None and param.grad.abs().sum() > 0, name
            assert torch.isfinite(param.grad).all(), name
        assert state.grad.abs().sum() > 0 and belief.grad.abs().sum() > 0

    @pytest.mark.parametrize(
        "kwargs, match",
        [
            (dict(kernel_size=2), "kernel_size must be a positive odd int, got 2"),
            (dict(mults=()), "mults must hold at least one stage"),
            (dict(image_shape=(3, 18, 16)), r"divisible by 2 \*\* len\(mults\) = 4, got 18x16"),
            (dict(image_shape=(16, 16)), r"image_shape must be \(C, H, W\), got \(16, 16\)"),
            (
                dict(num_blocks=3),
                r"belief_dim \(16\) and depth \* mults\[-1\] \(8\) must be divisible",
            ),
            (dict(units=0), "units must be a positive int, got 0"),
        ],
    )
    def test_bad_arguments(self, kwargs, match):
        with pytest.raises(ValueError, match=match):
            ReferenceImageDecoder(STATE, BELIEF, **{**SMALL, **kwargs})

    @pytest.mark.parametrize(
        "state_shape, belief_shape",
        [
            ((2, STATE + 1), (2, BELIEF)),
            ((2, STATE), (2, BELIEF - 1)),
            ((2, 3, STATE), (3, 2, BELIEF)),
        ],
    )
    def test_bad_input_shapes(self, state_shape, belief_shape):
        decoder = ReferenceImageDecoder(STATE, BELIEF, **SMALL)
        got = f"got {re.escape(str(state_shape))} and {re.escape(str(belief_shape))}"
        match = rf"\(\*batch, {STATE}\) and \(\*batch, {BELIEF}\).*{got}"
        with pytest.raises(ValueError, match=match):
            decoder(torch.zeros(state_shape), torch.zeros(belief_shape))

    def test_reconstruction_head_of_dreamer_v3_model_loss(self):
        torch.manual_seed(0)
        world_model = _StubWorldModel(ReferenceImageDecoder(STATE, BELIEF, **SMALL))
        pixels = torch.randint(0, 256, (2, 3, 3, 16, 16), dtype=torch.uint8)
        td = TensorDict(
            {
                "state": torch.randn(2, 3, STATE),
                "belief": torch.randn(2, 3, BELIEF),
                "action": torch.randn(2, 3, 2),
                "next": {
                    "pixels": pixels,
                    "reward": torch.randn(2, 3, 1),
                    "done": torch.zeros(2, 3, 1, dtype=torch.bool),
                },
            },
            [2, 3],
        )
        loss = DreamerV3ModelLoss(world_model, num_reward_bins=16, free_bits=0.1, reco_symlog=False)
        losses, _ = loss(td)
        # squared error against pixels / 255, summed over (C, H, W), averaged over (B, T)
        reco = world_model.decoder(td["state"], td["belief"])
        expected = (pixels.double() / 255.0 - reco.double()).pow(2).flatten(2).sum(-1).mean()
        # float64 reference of a float32 sum of 768 squares per frame: float32 accuracy, whatever
        # order TorchRL sums in.
        torch.testing.assert_close(losses["loss_model_reco"], expected.reshape(1).float(), rtol=1e-5, atol=0)
        losses["loss_model_reco"].sum().backward()
        assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in world_model.decoder.parameters())

    def test_state_dict_round_trip(self):
        decoder, copy = ReferenceImageDecoder(STATE, BELIEF, **SMALL), ReferenceImageDecoder(STATE, BELIEF, **SMALL)
        copy.load_state_dict(decoder.state_dict())
        state, belief = torch.randn(2, STATE), torch.randn(2, BELIEF)
        torch.testing.assert_close(copy(state, belief), decoder(state, belief))
