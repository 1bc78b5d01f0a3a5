"""Cached 0-dim tensors for the constants of per-step arithmetic.

Why: on CPU, ``tensor + 2.0`` wraps the Python number in a float64 0-dim tensor and
converts it to the tensor's dtype first, an extra ``copy_`` kernel per op (CUDA passes
the number as a kernel argument instead). A rollout does such an op a few times per
step (the update gate's bias, the actor's std bounds, the unimix mixture), so the
conversions add up: with a 0-dim tensor of the right dtype there is nothing to convert.
The values are the same.
"""

from __future__ import annotations

import torch

__all__ = ["scalar_like"]

_CACHE: dict[tuple, torch.Tensor] = {}


def scalar_like(value: float, like: torch.Tensor) -> torch.Tensor:
    """A cached 0-dim tensor holding ``value`` with ``like``'s dtype and device.

    Use it only where the op does not write into it (as an operand, not as an
    ``out=`` or an in-place target).

    Args:
        value (float): The constant.
        like (torch.Tensor): The tensor it meets (its dtype and device are used).

    Returns:
        A 0-dim tensor; the same object for the same ``(value, dtype, device)``.

    Examples:
        >>> import torch
        >>> x = torch.ones(3)
        >>> (x + scalar_like(2.0, x)).tolist()
        [3.0, 3.0, 3.0]
        >>> scalar_like(2.0, x) is scalar_like(2.0, x)
        True
    """
    key = (value, like.dtype, like.device)
    tensor = _CACHE.get(key)
    if tensor is None:
        with torch.inference_mode(False), torch.no_grad():
            tensor = _CACHE[key] = torch.tensor(value, dtype=like.dtype, device=like.device)
    return tensor
