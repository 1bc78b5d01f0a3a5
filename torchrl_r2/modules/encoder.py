"""The reference R2-Dreamer image encoder (stride-1 convolutions with max pooling).

TorchRL's :class:`~torchrl.modules.DreamerV3ImageEncoder` downsamples with stride-2 convolutions.
The official R2-Dreamer code (``NM512/r2dreamer``, ``networks.ConvEncoder``) runs each convolution
at stride 1 and halves the resolution with a 2x2 max pool; we provide that architecture as the
default for fidelity.

Speed, measured on 1 CPU thread (1024 frames 3x64x64, depth 16, forward + backward, process CPU
seconds, shared machine): the feature maps stay logically ``(N, C, H, W)`` but live in
``channels_last`` memory, which speeds up the oneDNN convolutions and the max pool: about 7.0-7.5 s
against 10.9 s in contiguous NCHW. On such maps the channel RMSNorm as ``F.rms_norm`` over the
``movedim(-3, -1)`` view (no copy) measured 7.3-7.6 s, against 8.3-8.8 s for the permute-free
``x * rsqrt(mean(x^2, dim=-3) + eps)``; in contiguous NCHW the two were equal (10.9 s).
"""

from __future__ import annotations

import math

import torch
from torch import nn

from torchrl_r2.modules.rms_norm import ChannelRMSNorm
from torchrl_r2.validation import check_conv_args, check_image_size, check_positive_int

__all__ = ["ReferenceImageEncoder", "frames_as_maps"]

# A unit normal truncated at +-2 std has std 0.8796 = 1 / 1.1368: the gain restores unit variance.
_TRUNC_NORMAL_GAIN = 1.1368


def dreamer_init_(module: nn.Module) -> None:
    """Reference init (``tools.weight_init_``) for one module; use it with :meth:`nn.Module.apply`.

    Every weight of rank >= 2 (Linear, Conv2d, block-linear) is drawn from a normal with mean 0
    and std ``1.1368 * sqrt(1 / fan_in)`` truncated at +-2 std, and its bias is zeroed. ``fan_in``
    is torch's: the numel of one output slice (``in`` for Linear, ``in * k * k`` for Conv2d, ``I``
    for a block-linear weight stored as ``(O/G, I/G, G)``). Norm scales (rank 1) are left alone.
    """
    weight = getattr(module, "weight", None)
    if not isinstance(weight, torch.Tensor) or weight.dim() < 2:
        return
    std = _TRUNC_NORMAL_GAIN * math.sqrt(1.0 / weight[0].numel())
    nn.init.trunc_normal_(weight, mean=0.0, std=std, a=-2.0 * std, b=2.0 * std)
    bias = getattr(module, "bias", None)
    if isinstance(bias, torch.Tensor):
        nn.init.zeros_(bias)


def frames_as_maps(image: torch.Tensor) -> torch.Tensor:
    """``(*batch, C, H, W)`` frames as float32 ``(N, C, H, W)`` maps in ``[-0.5, 0.5]``, ``channels_last`` memory.

    ``uint8`` frames become ``x / 255 - 0.5``, float frames in ``[0, 1]`` ``x - 0.5``, in float32
    whatever their precision (autocast still applies to the convolutions). No layout copy when
    the frames are stored HWC.

    Examples:
        >>> import torch
        >>> maps = frames_as_maps(torch.full((2, 5, 3, 4, 4), 255, dtype=torch.uint8))
        >>> maps.shape, maps.is_contiguous(memory_format=torch.channels_last), maps.max().item()
        (torch.Size([10, 3, 4, 4]), True, 0.5)
    """
    image = image.reshape(-1, *image.shape[-3:]).contiguous(memory_format=torch.channels_last)
    if image.is_floating_point():
        return image.float() - 0.5
    return image.float().div_(255.0).sub_(0.5)


class ReferenceImageEncoder(nn.Module):
    """Image encoder of the official R2-Dreamer code (``ConvEncoder``), after DreamerV3.

    Reference: Morihira et al., R2-Dreamer (ICLR 2026); Hafner et al., DreamerV3
    (https://arxiv.org/abs/2301.04104). Each stage is Conv2d(k, stride 1, SAME padding, bias) ->
    MaxPool2d(2, 2) -> channel RMSNorm -> SiLU with ``depth * mult`` output channels, so 64x64
    becomes 4x4 after four stages. The final map is flattened in ``(C, H, W)`` order; there is no
    linear layer. Weights follow the reference init (truncated normal, std
    ``1.1368 / sqrt(fan_in)``, zero bias, unit norm scales). At depth 16 it has 220,416 parameters.

    Args:
        in_channels (int, optional): image channels ``C``. Defaults to 3.
        depth (int, optional): base width; stage ``i`` has ``depth * mults[i]`` channels.
            Defaults to 16 (12M).
        mults (tuple[int, ...], optional): channel multiplier of each stage.
            Defaults to ``(2, 3, 4, 4)``.
        kernel_size (int, optional): positive odd convolution kernel size. Defaults to 5.
        norm_eps (float, optional): RMSNorm epsilon. Defaults to ``1e-4``.
        device (torch.device, optional): device of the parameters. Defaults to ``None``.

    The input ``image`` has shape ``(*batch, C, H, W)`` with any leading dims, ``uint8`` in
    ``[0, 255]`` (divided by 255) or floating point in ``[0, 1]``; it is shifted by ``-0.5``. ``H``
    and ``W`` must be divisible by ``2 ** len(mults)``.

    Returns:
        torch.Tensor: the embedding e_t, ``(*batch, E)`` with ``E = output_features((C, H, W))``.

    Examples:
        >>> import torch
        >>> from torchrl_r2.modules import ReferenceImageEncoder
        >>> encoder = ReferenceImageEncoder(depth=4, mults=(1, 2))
        >>> image = torch.randint(0, 256, (2, 5, 3, 16, 16), dtype=torch.uint8)
        >>> encoder(image).shape
        torch.Size([2, 5, 128])
        >>> encoder.output_features((3, 16, 16))
        128
    """

    def __init__(
        self,
        in_channels: int = 3,
        depth: int = 16,
        mults: tuple[int, ...] = (2, 3, 4, 4),
        kernel_size: int = 5,
        norm_eps: float = 1e-4,
        device=None,
    ):
        super().__init__()
        check_positive_int("in_channels", in_channels)
        mults = tuple(mults)
        check_conv_args(depth, mults, kernel_size, norm_eps)
        self.in_channels = in_channels
        self.num_stages = len(mults)
        layers = []
        channels = in_channels
        for mult in mults:
            out_channels = depth * mult
            layers += [
                nn.Conv2d(channels, out_channels, kernel_size, padding=kernel_size // 2, device=device),
                nn.MaxPool2d(2, 2),
                ChannelRMSNorm(out_channels, norm_eps, device=device),
                nn.SiLU(),
            ]
            channels = out_channels
        self.out_channels = channels
        self.layers = nn.Sequential(*layers)
        self.apply(dreamer_init_)

    def output_features(self, image_shape: tuple[int, int, int]) -> int:
        """Embedding size ``E`` for ``(C, H, W)`` images (1024 for ``(3, 64, 64)`` at depth 16)."""
        if len(image_shape) != 3:
            raise ValueError(f"image_shape must be (C, H, W), got {tuple(image_shape)}.")
        channels, height, width = image_shape
        if channels != self.in_channels:
            raise ValueError(f"image_shape must have C = in_channels = {self.in_channels}, got {tuple(image_shape)}.")
        check_image_size("image_shape", height, width, self.num_stages)
        return self.out_channels * (height >> self.num_stages) * (width >> self.num_stages)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        if image.dim() < 3 or image.shape[-3] != self.in_channels:
            raise ValueError(f"image must have shape (*batch, {self.in_channels}, H, W), got {tuple(image.shape)}.")
        if image.dtype != torch.uint8 and not image.is_floating_point():
            raise TypeError(f"image must be uint8 in [0, 255] or floating point in [0, 1]; got {image.dtype}.")
        height, width = image.shape[-2:]
        check_image_size(f"image of shape {tuple(image.shape)}", height, width, self.num_stages)
        # (N, C_last, H/2**n, W/2**n)
        hidden = self.layers(frames_as_maps(image))
        # (*batch, E), flattened in (C, H, W) order
        return hidden.reshape(*image.shape[:-3], -1)
