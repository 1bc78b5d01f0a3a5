"""TorchRL's stride-2 DreamerV3 image encoder with its feature maps in ``channels_last`` memory.

:class:`~torchrl.modules.DreamerV3ImageEncoder` (``R2DreamerConfig.encoder="torchrl"``, the
cpu_demo's encoder) reshapes its frames to contiguous ``(N, C, H, W)``, so each channel RMSNorm
runs over the strided ``movedim(-3, -1)`` view of a channels-first map: on CPU its reduction
over ``C`` then walks memory with a stride of ``H * W``. :class:`StrideTwoImageEncoder` is the
same module (same layers, parameters, state dict and maths) fed ``channels_last`` frames: the
oneDNN convolutions keep that layout, every norm reduces over contiguous channels, and the
output is flattened in ``(C, H, W)`` order as before.

Measured on 1 CPU thread (512 frames 3x64x64, ``tiny``'s depth 8 and mults (2, 3, 4, 4),
forward and backward, bf16 autocast, process CPU seconds): 0.25-0.31 s against 0.39-0.45 s
for the channels-first module; the first map's norm reduction alone went from 85 ms to 3 ms.
"""

from __future__ import annotations

import torch
from torchrl.modules import DreamerV3ImageEncoder

from torchrl_r2.modules.encoder import frames_as_maps

__all__ = ["StrideTwoImageEncoder"]


class StrideTwoImageEncoder(DreamerV3ImageEncoder):
    """:class:`~torchrl.modules.DreamerV3ImageEncoder` run on ``channels_last`` feature maps.

    Stride-2 convolutions, each followed by a channel RMSNorm and SiLU (TorchRL's layers and
    init). Only the memory layout of the maps differs from TorchRL's forward; the values agree to
    float rounding (oneDNN may pick another convolution algorithm for the other layout).

    Args:
        in_channels (int, optional): Image channels. Defaults to 3.
        depth (int, optional): Base channel count. Defaults to 64.
        mults (tuple[int, ...], optional): Channel multiplier of each stage. Defaults to
            ``(2, 3, 4, 4)``.
        kernel_size (int, optional): Odd kernel size. Defaults to 5.
        norm_eps (float, optional): RMSNorm epsilon. Defaults to ``1e-4``.
        device (torch.device, optional): Of the parameters.

    Input ``(*batch, C, H, W)``, ``uint8`` in ``[0, 255]`` or float in ``[0, 1]``; output
    ``(*batch, output_features((C, H, W)))``.

    Examples:
        >>> import torch
        >>> encoder = StrideTwoImageEncoder(depth=4, mults=(1, 2), kernel_size=3)
        >>> image = torch.randint(0, 256, (2, 5, 3, 16, 16), dtype=torch.uint8)
        >>> encoder(image).shape
        torch.Size([2, 5, 128])
    """

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        if image.dim() < 3:
            raise ValueError(f"image must have shape (*batch, C, H, W), got {tuple(image.shape)}.")
        # (N, C_last, h, w) in channels_last memory, from TorchRL's x / 255 - 0.5 (or x - 0.5 for floats)
        features = self.layers(frames_as_maps(image))
        # (*batch, E), flattened in (C, H, W) order
        return features.reshape(*image.shape[:-3], -1)
