from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_r2 import DreamerNets, R2DreamerConfig
from torchrl_r2.analysis.policy import FirstStepPolicy
from torchrl_r2.analysis.saliency import (
    gaussian_blur,
    gaussian_masks,
    occlusion_centres,
    occlusion_saliency,
    overlay,
    upsample_saliency,
)


def _numpy_mask(i: int, j: int, height: int, width: int, sigma: float) -> np.ndarray:
    """The occlusion mask written pixel by pixel from its formula."""
    mask = np.empty((height, width))
    for y in range(height):
        for x in range(width):
            mask[y, x] = math.exp(-((y - i) ** 2 + (x - j) ** 2) / (2 * sigma**2))
    return mask


def _numpy_blur(image: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian blur of (C, H, W) with a dense 2-D kernel cut at 4 sigma and edge padding."""
    radius = max(1, int(4 * sigma + 0.5))
    offsets = np.arange(-radius, radius + 1)
    kernel = np.exp(-(offsets[:, None] ** 2 + offsets[None, :] ** 2) / (2 * sigma**2))
    kernel /= kernel.sum()
    padded = np.pad(image, ((0, 0), (radius, radius), (radius, radius)), mode="edge")
    out = np.zeros_like(image)
    height, width = image.shape[-2:]
    for y in range(height):
        for x in range(width):
            window = padded[:, y : y + 2 * radius + 1, x : x + 2 * radius + 1]
            out[:, y, x] = (window * kernel).sum((-2, -1))
    return out


def _toy_policy(height: int, width: int) -> nn.Module:
    torch.manual_seed(0)
    return nn.Sequential(
        nn.Conv2d(3, 4, 3, padding=1),
        nn.Tanh(),
        nn.Flatten(),
        nn.Linear(4 * height * width, 2),
        nn.Tanh(),
    ).double()


class TestMasksAndBlur:
    def test_centres_grid(self):
        centres = occlusion_centres(11, 7, stride=5)
        assert centres.tolist() == [[r, c] for r in (0.0, 5.0, 10.0) for c in (0.0, 5.0)]
        with pytest.raises(ValueError, match="stride must be a positive int, got 0"):
            occlusion_centres(4, 4, stride=0)

    def test_mask_matches_formula(self):
        centres = occlusion_centres(12, 9, stride=4).double()
        masks = gaussian_masks(centres, 12, 9, sigma=2.5)
        assert masks.shape == (9, 12, 9)
        for mask, (i, j) in zip(masks, centres.long().tolist()):
            np.testing.assert_allclose(mask.numpy(), _numpy_mask(i, j, 12, 9, 2.5), rtol=1e-12)

    def test_mask_is_a_normalised_gaussian(self):
        # Peak 1 at the centre, and 2 pi sigma^2 times a unit-mass Gaussian away from the edges.
        sigma = 5.0
        mask = gaussian_masks(torch.tensor([[40.0, 40.0]], dtype=torch.float64), 81, 81, sigma)[0]
        assert mask[40, 40] == 1.0 and mask.max() == 1.0 and (mask > 0).all()
        torch.testing.assert_close(mask.sum(), torch.tensor(2 * math.pi * sigma**2, dtype=torch.float64))
        torch.testing.assert_close(mask, mask.flip(0))
        torch.testing.assert_close(mask, mask.T)

    def test_mask_bad_input(self):
        with pytest.raises(ValueError, match=r"centres must have shape \(M, 2\), got \(3,\)"):
            gaussian_masks(torch.zeros(3), 4, 4)
        with pytest.raises(ValueError, match="sigma must be > 0, got 0"):
            gaussian_masks(torch.zeros(1, 2), 4, 4, sigma=0)

    @pytest.mark.parametrize("sigma", [0.7, 3.0])
    def test_blur_matches_dense_kernel(self, sigma):
        image = torch.rand(2, 13, 10, dtype=torch.float64)
        np.testing.assert_allclose(gaussian_blur(image, sigma).numpy(), _numpy_blur(image.numpy(), sigma), atol=1e-12)

    def test_blur_rejects_integers(self):
        with pytest.raises(TypeError, match="float tensor, got torch.uint8"):
            gaussian_blur(torch.zeros(1, 4, 4, dtype=torch.uint8))


class TestOcclusionSaliency:
    def test_batched_equals_per_position_loop(self):
        height, width, stride, sigma, blur_sigma = 14, 11, 3, 2.0, 1.5
        policy = _toy_policy(height, width)
        frame = torch.rand(3, height, width, dtype=torch.float64)
        saliency = occlusion_saliency(policy, frame, stride=stride, sigma=sigma, blur_sigma=blur_sigma)
        # The formula, one occlusion position at a time.
        image = frame.numpy()
        blurred = _numpy_blur(image, blur_sigma)
        with torch.no_grad():
            reference = policy(frame[None].double())[0].numpy()
            expected = np.zeros((math.ceil(height / stride), math.ceil(width / stride)))
            for a, i in enumerate(range(0, height, stride)):
                for b, j in enumerate(range(0, width, stride)):
                    mask = _numpy_mask(i, j, height, width, sigma)
                    perturbed = image * (1 - mask) + blurred * mask
                    output = policy(torch.from_numpy(perturbed)[None])[0].numpy()
                    expected[a, b] = 0.5 * ((reference - output) ** 2).sum()
        assert saliency.shape == expected.shape == (5, 4) and not saliency.requires_grad
        assert (expected > 0).all()
        np.testing.assert_allclose(saliency.numpy(), expected, rtol=1e-5, atol=1e-12)

    def test_one_policy_call_for_all_positions_and_chunks_agree(self):
        calls = []
        policy = _toy_policy(10, 10).float()

        def counted(frames):
            calls.append(frames.shape[0])
            return policy(frames)

        frame = torch.rand(3, 10, 10)
        full = occlusion_saliency(counted, frame, stride=2)
        assert calls == [1, 25]
        chunked = occlusion_saliency(counted, frame, stride=2, chunk_size=7)
        assert calls[2:] == [1, 7, 7, 7, 4]
        torch.testing.assert_close(full, chunked)

    def test_policy_ignoring_the_image_gives_zero(self):
        bias = torch.tensor([0.3, -0.2])
        saliency = occlusion_saliency(lambda x: bias.expand(x.shape[0], 2), torch.rand(3, 12, 12))
        assert saliency.shape == (3, 3) and (saliency == 0).all()

    def test_peak_at_the_pixel_the_policy_reads(self):
        frame = torch.rand(3, 30, 30)
        saliency = occlusion_saliency(lambda x: x[:, :, 21, 9], frame, stride=3, sigma=2.0)
        assert divmod(int(saliency.argmax()), saliency.shape[1]) == (7, 3)

    def test_uint8_frames_are_scaled_to_unit_range(self):
        policy = _toy_policy(10, 10).float()
        frame = torch.randint(0, 256, (3, 10, 10), dtype=torch.uint8)
        torch.testing.assert_close(occlusion_saliency(policy, frame), occlusion_saliency(policy, frame.float() / 255))

    def test_bad_input(self):
        with pytest.raises(ValueError, match=r"frame must have shape \(C, H, W\), got \(1, 3, 8, 8\)"):
            occlusion_saliency(lambda x: x, torch.rand(1, 3, 8, 8))
        with pytest.raises(ValueError, match=r"policy must map \(N, C, H, W\) frames to \(N, ...\)"):
            occlusion_saliency(lambda x: x[:1].flatten(1), torch.rand(3, 8, 8))


class TestUpsample:
    def test_bilinear_between_grid_pixels_and_held_after(self):
        grid = torch.tensor([[0.0, 3.0], [6.0, 9.0]])
        full = upsample_saliency(grid, 5, 5, stride=3)
        expected = torch.tensor([[0.0, 1, 2, 3, 3], [2, 3, 4, 5, 5], [4, 5, 6, 7, 7], [6, 7, 8, 9, 9], [6, 7, 8, 9, 9]])
        torch.testing.assert_close(full, expected)

    def test_overlay_keeps_the_frame_where_the_map_is_zero(self):
        frame = np.random.default_rng(0).integers(0, 256, (4, 4, 3), dtype=np.uint8)
        np.testing.assert_array_equal(overlay(frame, np.zeros((4, 4)), scale=3), frame.repeat(3, 0).repeat(3, 1))


def _pixel_nets(**config) -> DreamerNets:
    torch.manual_seed(0)
    return DreamerNets(R2DreamerConfig(size="tiny", **config), action_dim=2, observation_shape=(3, 16, 16))


class TestFirstStepPolicy:
    def test_matches_the_acting_policy_at_reset(self):
        # No unimix and sharp posterior logits: the acting policy's sample is then the mode.
        nets = _pixel_nets(unimix=0.0)
        with torch.no_grad():
            # Random biases and norm scales, so that the reset belief Deter(0, 0, 0) is not zero.
            for param in nets.prior.parameters():
                if param.dim() == 1:
                    param.uniform_(0.5, 1.5)
            last = nets.posterior.obs_rnn_to_post_projector[-1]
            last.weight.mul_(1e4)
            last.bias.mul_(1e4)
        frames = torch.randint(0, 256, (4, 3, 16, 16), dtype=torch.uint8)
        reset = TensorDict(
            {
                "pixels": frames,
                "state": torch.randn(4, nets.state_dim),  # discarded at is_init
                "belief": torch.randn(4, nets.belief_dim),
                "previous_action": torch.randn(4, 2),
                "is_init": torch.ones(4, 1, dtype=torch.bool),
            },
            [4],
        )
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            acting = nets.acting_policy()(reset)
            assert acting["belief"].abs().min() > 0
            acting = acting["action"]
            for latent in ("mode", "probs"):
                torch.testing.assert_close(FirstStepPolicy(nets, latent)(frames.float() / 255), acting)

    def test_deterministic_and_image_dependent(self):
        policy = FirstStepPolicy(_pixel_nets())
        frames = torch.rand(3, 3, 16, 16)
        with torch.no_grad():
            first, second = policy(frames), policy(frames)
        torch.testing.assert_close(first, second, rtol=0, atol=0)
        assert first.shape == (3, 2) and not torch.allclose(first[0], first[1])
        assert occlusion_saliency(policy, frames[0], stride=4).max() > 0

    def test_bad_configuration(self):
        proprio = DreamerNets(R2DreamerConfig(size="tiny"), action_dim=2, observation_shape=(5,))
        with pytest.raises(ValueError, match="saliency needs a pixel agent"):
            FirstStepPolicy(proprio)
        with pytest.raises(ValueError, match="latent='sample' is unknown"):
            FirstStepPolicy(_pixel_nets(), latent="sample")
