"""The reference R2-Dreamer image decoder (nearest upsampling + stride-1 convolutions).

TorchRL's :class:`~torchrl.modules.DreamerV3ImageDecoder` runs stride-2 transposed convolutions on
the concatenated latent and outputs unbounded pixels. The official R2-Dreamer code
(``NM512/r2dreamer``, ``networks.ConvDecoder``, built only for the Dreamer baseline,
``model/method=dreamer``) projects the belief and the stochastic state separately, upsamples with
nearest-neighbour resizing followed by stride-1 convolutions and ends with a sigmoid; we provide
that architecture for fidelity. Its output is in ``[0, 1]``: pair it with
:class:`~torchrl_r2.objectives.ReconstructionWorldModelLoss` (the Dreamer baseline) or TorchRL's
``DreamerV3ModelLoss(..., reco_symlog=False)``, which compare it with ``uint8`` pixels / 255.

Speed, measured on 1 CPU thread (12M size, 1024 frames, forward + backward, process CPU seconds,
shared machine): ``channels_last`` feature maps took 8.7 s against 14.8 s in contiguous NCHW, and
computing each upsample + convolution as one folded low-resolution convolution (``_UpsampleConv2d``,
the same function and parameters) brought it to about 4.4 s.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from torchrl_r2.modules.encoder import dreamer_init_
from torchrl_r2.modules.rms_norm import ChannelRMSNorm, RMSNorm
from torchrl_r2.validation import check_conv_args, check_image_size, check_positive_int

__all__ = ["ReferenceImageDecoder"]


class _BlockLinear(nn.Module):
    """``G`` independent linear maps over equal feature blocks, with a bias over the full output.

    The weight is stored as ``(O/G, I/G, G)`` (as in the reference and DreamerV3-JAX), so that
    torch's fan-in, and hence :func:`dreamer_init_`, uses the full input width ``I``. TorchRL's
    private block-linear stores ``(G, I/G, O/G)``, whose torch fan-in would be ``I/G * O/G``.
    Input ``(N, I)``; output ``(N, O)`` laid out ``(G, O/G)``: block ``g`` writes
    ``[g * O/G, (g + 1) * O/G)`` from input features ``[g * I/G, (g + 1) * I/G)``.
    """

    def __init__(self, in_features: int, out_features: int, num_blocks: int, device=None):
        super().__init__()
        self.num_blocks = num_blocks
        block_out, block_in = out_features // num_blocks, in_features // num_blocks
        self.weight = nn.Parameter(torch.empty(block_out, block_in, num_blocks, device=device))
        self.bias = nn.Parameter(torch.zeros(out_features, device=device))

    def forward(self, value: torch.Tensor) -> torch.Tensor:
        # (N, G, I/G)
        value = value.unflatten(-1, (self.num_blocks, -1))
        # (N, G, O/G)
        value = torch.einsum("ngi,oig->ngo", value, self.weight)
        # (N, O)
        return value.flatten(-2) + self.bias


class _UpsampleConv2d(nn.Conv2d):
    """Nearest 2x upsampling then a stride-1 SAME convolution, computed without the upsampled map.

    Same parameters (an ``nn.Conv2d`` weight ``(O, I, k, k)`` and bias) and same function as
    ``Conv2d(k, padding=k // 2)(Upsample(scale_factor=2, mode="nearest")(x))``. With ``r = k // 2``,
    tap ``j`` of output row ``2i + a`` reads upsampled row ``2i + a + j - r``, which is input row
    ``i + (a + j - r) // 2``. Summing the taps that read the same input row folds the kernel of each
    phase ``a`` to ``k' = 2 * ceil(r / 2) + 1`` taps (3 for k = 5). One low-resolution convolution
    then gives the four phases ``(a, b)`` as ``4 * O`` channels, which ``pixel_shuffle``
    interleaves. This needs ``(k' / k) ** 2`` of the multiply-adds (9/25 for k = 5): the 12M
    decoder's four stages took 2.9 s instead of 7.6 s forward + backward on 1024 frames, 1 thread.
    """

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, device=None):
        super().__init__(in_channels, out_channels, kernel_size, padding=kernel_size // 2, device=device)
        radius = kernel_size // 2
        self.folded_padding = (radius + 1) // 2
        # (2, k', k): fold[a, t, j] = 1 when tap j of output phase a reads folded input tap t
        fold = torch.zeros(2, 2 * self.folded_padding + 1, kernel_size)
        for phase in range(2):
            for tap in range(kernel_size):
                fold[phase, (phase + tap - radius) // 2 + self.folded_padding, tap] = 1.0
        self.register_buffer("fold", fold.to(device), persistent=False)

    def forward(self, value: torch.Tensor) -> torch.Tensor:
        fold = self.fold.to(self.weight.dtype)
        # (O, 2, 2, I, k', k'): the kernel of output phase (a, b)
        weight = torch.einsum("atj,oiju,bsu->oabits", fold, self.weight, fold)
        # (N, 4*O, h, w), channel o*4 + a*2 + b
        bias = self.bias.repeat_interleave(4)
        value = F.conv2d(value, weight.flatten(0, 2), bias, padding=self.folded_padding)
        # (N, O, 2h, 2w)
        return F.pixel_shuffle(value, 2)


class ReferenceImageDecoder(nn.Module):
    """Image decoder of the official R2-Dreamer code (``ConvDecoder``), for the Dreamer baseline.

    Reference: Morihira et al., R2-Dreamer (ICLR 2026); Hafner et al., DreamerV3
    (https://arxiv.org/abs/2301.04104). With ``C_last = depth * mults[-1]``, ``n = len(mults)`` and
    the start resolution ``h x w = H / 2**n x W / 2**n``:

    .. code-block:: text

        from belief: BlockLinear(D -> h*w*C_last, G blocks); block g: channel group g of all cells
        from state:  Linear(S*K -> 2 units) -> RMSNorm -> SiLU -> Linear(2 units -> h*w*C_last)
        x = SiLU(ChannelRMSNorm(from_belief + from_state))                    (N, C_last, h, w)
        for width in reversed(depth * mults[:-1]):
            x = SiLU(ChannelRMSNorm(Conv_k(Upsample_2x(x))))                  stride 1, SAME, bias
        image = sigmoid(Conv_k(Upsample_2x(x)))                                (N, C, H, W)

    Weights follow the reference init (truncated normal, std ``1.1368 / sqrt(fan_in)``, zero bias,
    unit norm scales; the block-linear fan-in is the full ``D``). At the 12M size (state 512, belief
    2048, depth 16, units 256) it has 1,272,003 parameters, the reference's 1.27 M: block-linear
    2048 * 1024 / 8 + 1024 = 263,168; state MLP 512 * 512 + 512 + 512 (norm) + 512 * 1024 + 1024 =
    788,480; start norm 64; convolutions with their norms 64->64, 64->48, 48->32: 102,528 + 76,896 +
    38,464; output convolution 32->3: 2,403.

    Args:
        state_dim (int): flat stochastic state size ``S*K``.
        belief_dim (int): belief (deterministic state) size ``D``, divisible by ``num_blocks``.
        image_shape (tuple[int, int, int], optional): decoded ``(C, H, W)``; ``H`` and ``W``
            divisible by ``2 ** len(mults)``. Defaults to ``(3, 64, 64)``.
        depth (int, optional): base width, as in the encoder. Defaults to 16 (12M).
        mults (tuple[int, ...], optional): the encoder's channel multipliers; ``depth * mults[-1]``
            must be divisible by ``num_blocks``. Defaults to ``(2, 3, 4, 4)``.
        kernel_size (int, optional): positive odd convolution kernel size. Defaults to 5.
        units (int, optional): the state MLP is ``2 * units`` wide. Defaults to 256 (12M).
        num_blocks (int, optional): blocks ``G`` of the belief projection. Defaults to 8.
        norm_eps (float, optional): RMSNorm epsilon. Defaults to ``1e-4``.
        device (torch.device, optional): device of the parameters. Defaults to ``None``.

    ``forward(state, belief)`` takes the flat stochastic state ``(*batch, S*K)`` and the belief
    ``(*batch, D)`` (same leading dims).

    Returns:
        torch.Tensor: the reconstructed image, ``(*batch, C, H, W)`` in ``[0, 1]``.

    Examples:
        >>> import torch
        >>> from torchrl_r2.modules import ReferenceImageDecoder
        >>> decoder = ReferenceImageDecoder(
        ...     16, 32, image_shape=(3, 16, 16), depth=4, mults=(2, 2), units=8
        ... )
        >>> decoder(torch.zeros(2, 5, 16), torch.randn(2, 5, 32)).shape
        torch.Size([2, 5, 3, 16, 16])
    """

    def __init__(
        self,
        state_dim: int,
        belief_dim: int,
        image_shape: tuple[int, int, int] = (3, 64, 64),
        depth: int = 16,
        mults: tuple[int, ...] = (2, 3, 4, 4),
        kernel_size: int = 5,
        units: int = 256,
        num_blocks: int = 8,
        norm_eps: float = 1e-4,
        device=None,
    ):
        super().__init__()
        mults = tuple(mults)
        check_conv_args(depth, mults, kernel_size, norm_eps)
        check_positive_int("state_dim", state_dim)
        check_positive_int("belief_dim", belief_dim)
        check_positive_int("units", units)
        check_positive_int("num_blocks", num_blocks)
        if len(image_shape) != 3:
            raise ValueError(f"image_shape must be (C, H, W), got {tuple(image_shape)}.")
        channels, height, width = image_shape
        check_positive_int("image_shape[0] (channels)", channels)
        check_image_size(f"image_shape {tuple(image_shape)}", height, width, len(mults))
        widths = [depth * mult for mult in mults]
        if belief_dim % num_blocks or widths[-1] % num_blocks:
            raise ValueError(
                f"belief_dim ({belief_dim}) and depth * mults[-1] ({widths[-1]}) must be divisible "
                f"by num_blocks ({num_blocks})."
            )
        self.state_dim, self.belief_dim, self.num_blocks = state_dim, belief_dim, num_blocks
        self.image_shape = (channels, height, width)
        # (C_last, h, w): the map the upsampling stages start from
        self.start_shape = (widths[-1], height >> len(mults), width >> len(mults))
        start_features = math.prod(self.start_shape)
        self.belief_projection = _BlockLinear(belief_dim, start_features, num_blocks, device=device)
        self.state_projection = nn.Sequential(
            nn.Linear(state_dim, 2 * units, device=device),
            RMSNorm(2 * units, eps=norm_eps, device=device),
            nn.SiLU(),
            nn.Linear(2 * units, start_features, device=device),
        )
        self.start_norm = ChannelRMSNorm(widths[-1], norm_eps, device=device)
        layers: list[nn.Module] = []
        in_channels = widths[-1]
        for out_channels in reversed(widths[:-1]):
            layers += [
                _UpsampleConv2d(in_channels, out_channels, kernel_size, device=device),
                ChannelRMSNorm(out_channels, norm_eps, device=device),
                nn.SiLU(),
            ]
            in_channels = out_channels
        layers += [
            _UpsampleConv2d(in_channels, channels, kernel_size, device=device),
            nn.Sigmoid(),
        ]
        self.layers = nn.Sequential(*layers)
        self.apply(dreamer_init_)

    def forward(self, state: torch.Tensor, belief: torch.Tensor) -> torch.Tensor:
        if (
            state.dim() < 1
            or belief.dim() < 1
            or state.shape[-1] != self.state_dim
            or belief.shape[-1] != self.belief_dim
            or state.shape[:-1] != belief.shape[:-1]
        ):
            raise ValueError(
                f"state and belief must have shapes (*batch, {self.state_dim}) and "
                f"(*batch, {self.belief_dim}) with the same leading dims, "
                f"got {tuple(state.shape)} and {tuple(belief.shape)}."
            )
        batch_shape = belief.shape[:-1]
        channels, height, width = self.start_shape
        # (N, h*w*C_last) laid out (G, h, w, C_last/G)
        from_belief = self.belief_projection(belief.reshape(-1, self.belief_dim))
        # (N, h, w, G, C_last/G) -> (N, h, w, C_last): block g owns channel group g
        from_belief = from_belief.view(-1, self.num_blocks, height, width, channels // self.num_blocks)
        from_belief = from_belief.permute(0, 2, 3, 1, 4).reshape(-1, height, width, channels)
        # (N, C_last, h, w) in channels_last memory
        from_belief = from_belief.permute(0, 3, 1, 2)
        # (N, h*w*C_last) laid out (h, w, C_last) -> (N, C_last, h, w) in channels_last memory
        from_state = self.state_projection(state.reshape(-1, self.state_dim))
        from_state = from_state.view(-1, height, width, channels).permute(0, 3, 1, 2)
        # (N, C_last, h, w)
        hidden = F.silu(self.start_norm(from_belief + from_state))
        # (N, C, H, W) in [0, 1]
        image = self.layers(hidden)
        # (*batch, C, H, W), contiguous
        return image.reshape(*batch_shape, *self.image_shape).contiguous()
