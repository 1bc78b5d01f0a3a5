"""Random-shift image augmentation (pad, then random crop back to size), DrQ style."""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from tensordict.utils import NestedKey

from torchrl_r2._torchrl_compat import TransformHooks

__all__ = ["RandomShift"]


class RandomShift(TransformHooks):
    """Shift images by a random integer offset in ``[-pad, pad]`` pixels (replicate padding).

    Each image ``[..., C, H, W]`` is padded by ``pad`` pixels on every side with its
    border values, then cropped back to ``H x W`` at a random offset: an integer
    translation of up to ``pad`` pixels in each direction (Kostrikov et al., 2020,
    "Image Augmentation Is All You Need"). Works on uint8 and float images and keeps
    the dtype. With ``same_across_time=True`` all frames of a sequence share one
    offset (the second-to-last batch dimension, ``T`` of a ``[B, T]`` replay
    sample, is treated as time), as DreamerPro's augmentation does. TorchRL has no
    such transform (pytorch/rl issue #32).

    Use it on replay samples (``buffer.append_transform(RandomShift(...))``) or call
    it on a TensorDict; environment observations pass through it too if it is put
    on an env.

    Args:
        pad (int, optional): Maximum shift in pixels. Defaults to ``4``.
        in_keys (sequence of NestedKey, optional): Image entries. Defaults to
            ``[("next", "pixels")]``.
        out_keys (sequence of NestedKey, optional): Defaults to ``in_keys`` (in place).
        same_across_time (bool, optional): One offset per sequence instead of per
            frame. Defaults to ``False``.
        generator (torch.Generator, optional): Source of the offsets (drawn on its
            device). Defaults to ``None``: torch's default generator on the
            images' device.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_r2.transforms import RandomShift
        >>> td = TensorDict({"next": {"pixels": torch.randint(0, 256, (2, 5, 3, 16, 16), dtype=torch.uint8)}}, [2, 5])
        >>> out = RandomShift(pad=3, same_across_time=True)(td)
        >>> out["next", "pixels"].shape, out["next", "pixels"].dtype
        (torch.Size([2, 5, 3, 16, 16]), torch.uint8)
    """

    def __init__(
        self,
        pad: int = 4,
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
        *,
        same_across_time: bool = False,
        generator: torch.Generator | None = None,
    ):
        if isinstance(pad, bool) or not isinstance(pad, int) or pad < 0:
            raise ValueError(f"RandomShift: pad must be a non-negative int, got {pad!r}.")
        in_keys = [("next", "pixels")] if in_keys is None else list(in_keys)
        super().__init__(in_keys=in_keys, out_keys=list(out_keys) if out_keys is not None else in_keys)
        self.pad = pad
        self.same_across_time = same_across_time
        self.generator = generator

    def _offsets(self, leading: tuple[int, ...], device: torch.device) -> torch.Tensor:
        # (*leading, 2) integer offsets in [0, 2 * pad]
        shape = leading
        if self.same_across_time:
            if len(leading) < 2:
                raise ValueError(
                    "RandomShift(same_across_time=True) needs images [..., T, C, H, W] with a time "
                    f"dimension; got leading dimensions {leading}."
                )
            shape = (*leading[:-1], 1)
        # Drawn where the generator lives, else on the images' device (no host copy; CUDA-graph safe).
        source = self.generator.device if self.generator is not None else device
        offsets = torch.randint(0, 2 * self.pad + 1, (*shape, 2), generator=self.generator, device=source)
        return offsets.to(device).expand(*leading, 2)

    def apply_to(self, image: torch.Tensor) -> torch.Tensor:
        if image.ndim < 3:
            raise ValueError(f"RandomShift expects images [..., C, H, W]; got shape {tuple(image.shape)}.")
        if not self.pad:
            return image
        *leading, channels, height, width = image.shape
        offsets = self._offsets(tuple(leading), image.device).reshape(-1, 2)
        # (N, C, H + 2p, W + 2p); replicate padding needs a float tensor
        flat = image.reshape(-1, channels, height, width)
        padded = F.pad(flat.float(), (self.pad,) * 4, mode="replicate").to(image.dtype)
        # (N, H) and (N, W) source rows and columns of each crop
        rows = torch.arange(height, device=image.device) + offsets[:, :1]
        cols = torch.arange(width, device=image.device) + offsets[:, 1:]
        batch = torch.arange(flat.shape[0], device=image.device)[:, None, None]
        # (N, H, W, C) -> (N, C, H, W)
        crops = padded.permute(0, 2, 3, 1)[batch, rows[:, :, None], cols[:, None, :]].permute(0, 3, 1, 2)
        return crops.reshape(image.shape)

    def invert(self, state: torch.Tensor) -> torch.Tensor:
        return state
