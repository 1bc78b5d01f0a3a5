"""RMS normalisation with a learned scale: TorchRL's maths, fewer passes over memory on CPU.

Every RMSNorm of the model (TorchRL's ``_DreamerV3RMSNorm`` and ``_DreamerV3ChannelRMSNorm``,
our encoder's and decoder's) computes ``y = x * rsqrt(mean(x^2) + eps) * w`` in float32 and
returns the input's dtype. On CUDA that is one fused ``F.rms_norm`` kernel forward and one
backward, and :func:`rms_norm` leaves it so. On CPU, torch 2.13 runs ``F.rms_norm`` as a chain of
elementwise ops and its backward as the autograd of that chain (about 6 leaf ops forward and 13
backward, each a full pass over the tensor). :class:`_CPURMSNorm` is the same function with a
hand-written backward::

    forward:  q = sqrt(|x|^2 + eps D) (one reduction, then hypot),   u = x / q,   y = sqrt(D) u w
    backward: p = sqrt(D) g u (= g x^),   g_w = sum_rows(p),   g_x = (sqrt(D) g w - u (p @ w)) / q

(``q / sqrt(D)`` is the rms and ``x^ = sqrt(D) u`` the normalised input.) It saves ``u`` and ``q``;
forward and backward are 4 and 6 ops, each one pass (a division by the per-row ``q`` is a plain
``div``: the fused ``addcdiv`` with a broadcast divisor runs 3x slower on CPU). On the
encoder's first feature map at ``tiny`` (16 x 32 frames of 32 x 32 x 16) forward and backward
took 65-81 ms against 115-155 ms for ``F.rms_norm`` (fp32, one thread, freed memory kept by
:mod:`torchrl_r2.cpu_memory`). The values agree with
``F.rms_norm`` to float32 rounding (the rms comes from ``vector_norm`` and ``hypot``, and the
sums run in another order).

Traced code (``torch.compile``, ``torch.fx``) and other devices take ``F.rms_norm``: a compiler
fuses it better than this, and CUDA has its fused kernel.

:func:`use_fast_rms_norm` swaps TorchRL's norm modules inside a model for :class:`RMSNorm` and
:class:`ChannelRMSNorm`, which hold the same ``weight`` parameter (the state dict is unchanged).
"""

from __future__ import annotations

import torch
from torch import nn

from torchrl_r2._torchrl_compat import TORCHRL_CHANNEL_RMS_NORM, TORCHRL_RMS_NORM, dreamer_v3_rms_norm
from torchrl_r2.cells import get_cell
from torchrl_r2.modules.scalars import scalar_like

__all__ = ["ChannelRMSNorm", "RMSNorm", "fuse_norm_activations", "rms_norm", "use_fast_rms_norm"]


class _CPURMSNorm(torch.autograd.Function):
    """``x * rsqrt(mean(x^2, -1) + eps) * w`` in float32, cast back to ``x``'s dtype; see the module."""

    @staticmethod
    def forward(ctx, value: torch.Tensor, weight: torch.Tensor, eps: float) -> torch.Tensor:
        with torch.autocast("cpu", enabled=False):
            unit, root = _unit_rows(value, eps)
            output = _scaled(unit, weight.float())
        ctx.save_for_backward(unit, weight, root)
        ctx.input_dtype = value.dtype
        return output.to(value.dtype)

    @staticmethod
    def backward(ctx, grad_output: torch.Tensor):
        unit, weight, root = ctx.saved_tensors
        with torch.autocast("cpu", enabled=False):
            grad32 = grad_output.float()
            features = unit.shape[-1]
            # (rows, D) g * x^ with x^ = sqrt(D) u: its column sums are the scale's gradient
            product = _scaled(grad32, unit).reshape(-1, features)
            grad_value = grad_weight = None
            if ctx.needs_input_grad[0]:
                weight32 = weight.float()
                # (..., 1) sum over the features of g w x^
                dot = torch.mv(product, weight32).reshape(*unit.shape[:-1], 1)
                # sqrt(D) / q * (g w - x^ dot / D) = (sqrt(D) g w - u dot) / q
                grad_value = torch.addcmul(_scaled(grad32, weight32), unit, dot, value=-1.0).div_(root)
                grad_value = grad_value.to(ctx.input_dtype)
            if ctx.needs_input_grad[1]:
                grad_weight = product.sum(0).to(weight.dtype)
        return grad_value, grad_weight, None


def _unit_rows(value: torch.Tensor, eps: float) -> tuple[torch.Tensor, torch.Tensor]:
    """``(u, q)`` in float32: ``q = sqrt(|x|^2 + eps D)`` per row and ``u = x / q`` (so ``x / rms = sqrt(D) u``)."""
    value32 = value.float()
    # (..., 1) sqrt(|x|^2 + eps D) = sqrt(D) * sqrt(mean(x^2) + eps): one reduction and a hypot
    norm = torch.linalg.vector_norm(value32, dim=-1, keepdim=True)
    root = torch.hypot(norm, scalar_like((eps * value.shape[-1]) ** 0.5, norm))
    return torch.div(value32, root), root


def _scaled(unit: torch.Tensor, other: torch.Tensor) -> torch.Tensor:
    """``sqrt(D) * unit * other`` (``D = unit.shape[-1]``) in one kernel."""
    return torch.addcmul(scalar_like(0.0, unit), unit, other, value=unit.shape[-1] ** 0.5)


def rms_norm(value: torch.Tensor, weight: torch.Tensor, eps: float) -> torch.Tensor:
    """RMS-normalise the last dim of ``value`` in float32, scale by ``weight``, return ``value``'s dtype.

    TorchRL's ``_dreamer_v3_rms_norm`` (``F.rms_norm`` in float32, cast back), which runs as it
    is on other devices and in traced code; on CPU in eager mode through :class:`_CPURMSNorm`
    (same values to float32 rounding, fewer passes).

    Args:
        value (torch.Tensor): ``[..., D]``, any float dtype.
        weight (torch.Tensor): ``[D]`` scale.
        eps (float): Added to the mean square.

    Returns:
        ``[..., D]`` in ``value.dtype``.

    Examples:
        >>> import torch
        >>> import torch.nn.functional as F
        >>> x, w = torch.randn(4, 8), torch.rand(8)
        >>> torch.allclose(rms_norm(x, w, 1e-4), F.rms_norm(x, (8,), w, 1e-4), atol=1e-6)
        True
    """
    if value.device.type == "cpu" and not (torch.compiler.is_compiling() or torch.jit.is_tracing()):
        if torch.is_grad_enabled() and (value.requires_grad or weight.requires_grad):
            return _CPURMSNorm.apply(value, weight, eps)
        with torch.autocast("cpu", enabled=False):
            unit, _ = _unit_rows(value, eps)
            return _scaled(unit, weight.float()).to(value.dtype)
    return dreamer_v3_rms_norm(value, weight, eps)


class RMSNorm(nn.Module):
    """RMS normalisation of the last dim with a learned scale and no shift (:func:`rms_norm`).

    Args:
        features (int): ``D``.
        eps (float, optional): Defaults to ``1e-4``.
        device (torch.device, optional): Of the scale.

    Examples:
        >>> import torch
        >>> RMSNorm(8)(torch.randn(3, 8)).shape
        torch.Size([3, 8])
    """

    def __init__(self, features: int, eps: float = 1e-4, device=None):
        super().__init__()
        self.eps = eps
        self.weight = nn.Parameter(torch.ones(features, device=device, dtype=torch.float32))

    def forward(self, value: torch.Tensor) -> torch.Tensor:
        return rms_norm(value, self.weight, self.eps)


class ChannelRMSNorm(RMSNorm):
    """:class:`RMSNorm` over the channels of ``(..., C, H, W)`` maps, optionally followed by an activation.

    On ``channels_last`` maps ``movedim(-3, -1)`` is a contiguous ``(..., H, W, C)`` view, so
    the norm runs without copies and its output moved back is ``channels_last`` again.

    :func:`fuse_norm_activations` moves the activation that follows the norm in an
    ``nn.Sequential`` into :attr:`activation` (same values), so that regional compilation
    (:func:`~torchrl_r2.regional_compile.compile_cells`) compiles the two as one cell, its
    :meth:`normalise` step: Inductor reads and writes the map once or twice each way where
    eager code takes about ten passes (``train.compile=regional``). The compiled cell serves
    the learner's update (fixed shapes); acting and targets under ``no_grad`` keep the eager
    path, so their batch sizes compile nothing.

    Args:
        features (int): ``C``.
        eps (float, optional): Defaults to ``1e-4``.
        device (torch.device, optional): Of the scale.
        activation (nn.Module, optional): Applied to the normalised map. Defaults to ``None``.

    Examples:
        >>> import torch
        >>> ChannelRMSNorm(3)(torch.randn(2, 3, 4, 4)).shape
        torch.Size([2, 3, 4, 4])
    """

    def __init__(self, features: int, eps: float = 1e-4, device=None, activation: nn.Module | None = None):
        super().__init__(features, eps, device=device)
        self.activation = activation

    def normalise(self, value: torch.Tensor) -> torch.Tensor:
        """The norm (and :attr:`activation`, when set) of ``(..., C, H, W)`` maps, uncompiled."""
        value = rms_norm(value.movedim(-3, -1), self.weight, self.eps).movedim(-1, -3)
        return value if self.activation is None else self.activation(value)

    def forward(self, value: torch.Tensor) -> torch.Tensor:
        cell = get_cell(self, "normalise")
        if cell is not None and torch.is_grad_enabled() and not torch.compiler.is_compiling():
            return cell(value)
        return self.normalise(value)


def fuse_norm_activations(model: nn.Module) -> list[ChannelRMSNorm]:
    """Move each ``nn.SiLU`` that follows a :class:`ChannelRMSNorm` in an ``nn.Sequential`` into the norm.

    The SiLU's place becomes an ``nn.Identity`` (neither holds parameters, so state dicts
    keep their keys) and the norm applies it: the same values, one module to compile.

    Args:
        model (nn.Module): Any module tree (the encoders' and the decoder's ``layers``).

    Returns:
        The norms that now hold an activation, in module order.

    Examples:
        >>> import torch
        >>> from torch import nn
        >>> layers = nn.Sequential(nn.Conv2d(3, 4, 3), ChannelRMSNorm(4), nn.SiLU())
        >>> [type(m).__name__ for m in fuse_norm_activations(layers)], type(layers[2]).__name__
        (['ChannelRMSNorm'], 'Identity')
    """
    fused = []
    for sequence in [m for m in model.modules() if isinstance(m, nn.Sequential)]:
        for index in range(len(sequence) - 1):
            norm, activation = sequence[index], sequence[index + 1]
            if isinstance(norm, ChannelRMSNorm) and norm.activation is None and type(activation) is nn.SiLU:
                norm.activation = activation
                sequence[index + 1] = nn.Identity()
                fused.append(norm)
    return fused


def _replacement(module: nn.Module) -> nn.Module | None:
    if isinstance(module, TORCHRL_CHANNEL_RMS_NORM):
        kind = ChannelRMSNorm
    elif isinstance(module, TORCHRL_RMS_NORM):
        kind = RMSNorm
    else:
        return None
    new = kind(module.weight.shape[0], module.eps, device=module.weight.device)
    new.weight = module.weight  # the same Parameter: optimisers and state dicts are unaffected
    return new


def use_fast_rms_norm(model: nn.Module) -> int:
    """Swap TorchRL's DreamerV3 norm modules inside ``model`` for :class:`RMSNorm` / :class:`ChannelRMSNorm`.

    The new modules hold the old ``weight`` parameters, so state dicts keep their keys and
    values. Call it before building an optimiser (it would still see the same parameters).

    Args:
        model (nn.Module): Any module tree.

    Returns:
        The number of modules swapped.

    Examples:
        >>> from torchrl.modules import DreamerV3MLP
        >>> mlp = DreamerV3MLP(4, 2, num_cells=8, depth=2)
        >>> use_fast_rms_norm(mlp)
        2
    """
    swapped = 0
    for parent in list(model.modules()):
        for name, child in list(parent.named_children()):
            new = _replacement(child)
            if new is not None:
                setattr(parent, name, new)
                swapped += 1
    return swapped
