"""Pure loss functions of R2-Dreamer (no modules, no state).

Shape letters follow ``docs/tensor_shapes.md``: ``N`` samples (``B*T`` in the world
model), ``E`` embedding features.
"""
from __future__ import annotations

import torch

from torchrl_r2.validation import check_number

__all__ = ["barlow_twins_loss", "barlow_twins_terms"]


def _standardise(x: torch.Tensor, eps: float) -> torch.Tensor:
    # (N, E): each feature to zero mean and unit (unbiased) std over the N samples
    return (x - x.mean(0)) / (x.std(0) + eps)


def _check_pair(projection: torch.Tensor, target: torch.Tensor, eps: float) -> None:
    for name, value in (("projection", projection), ("target", target)):
        if not isinstance(value, torch.Tensor):
            raise TypeError(f"barlow_twins_loss: {name} must be a torch.Tensor [..., D]; got {type(value).__name__}.")
    check_number("eps", eps, low=0, strict=True)
    if projection.ndim < 1 or target.ndim < 1:
        raise ValueError(
            "barlow_twins_loss expects inputs of shape [..., D]; got projection "
            f"{tuple(projection.shape)} and target {tuple(target.shape)}."
        )
    if projection.shape[-1] != target.shape[-1]:
        raise ValueError(
            "barlow_twins_loss needs the same feature size D for projection and target; "
            f"got projection {tuple(projection.shape)} (D={projection.shape[-1]}) and "
            f"target {tuple(target.shape)} (D={target.shape[-1]})."
        )
    if projection.numel() != target.numel():
        raise ValueError(
            "barlow_twins_loss needs the same number of samples in projection and target; "
            f"got projection {tuple(projection.shape)} and target {tuple(target.shape)}."
        )
    if projection.shape[-1] < 1:
        raise ValueError(
            f"barlow_twins_loss needs at least one feature (D >= 1); got projection {tuple(projection.shape)}."
        )
    n = projection.numel() // projection.shape[-1]
    if n < 2:
        raise ValueError(
            "barlow_twins_loss standardises over the samples and needs N >= 2 of them; "
            f"got projection {tuple(projection.shape)} (N={n})."
        )
    if not (projection.is_floating_point() and target.is_floating_point()):
        raise TypeError(
            "barlow_twins_loss expects floating-point inputs; got projection "
            f"{projection.dtype} and target {target.dtype}."
        )


def barlow_twins_terms(
    projection: torch.Tensor,
    target: torch.Tensor,
    *,
    eps: float = 1e-5,
    detach_target: bool = True,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Return the unweighted invariance and redundancy terms of Barlow Twins.

    ``invariance = sum_i (1 - C_ii)^2`` and ``redundancy = sum_{i != j} C_ij^2``,
    with ``C`` the cross-correlation matrix of :func:`barlow_twins_loss`. The
    correlation is computed in at least float32, also under autocast.

    Args:
        projection (torch.Tensor): ``k_t``, shape ``[..., D]``.
        target (torch.Tensor): ``e_t``, shape ``[..., D]`` with as many samples.
        eps (float, optional): Added to the per-feature std. Defaults to ``1e-5``.
        detach_target (bool, optional): Stop the gradient into ``target``.
            Defaults to ``True``.

    Returns:
        A pair of scalar tensors ``(invariance, redundancy)``.

    Examples:
        >>> import torch
        >>> from torchrl_r2.objectives.functional import barlow_twins_terms
        >>> x = torch.randn(1000, 8)
        >>> invariance, redundancy = barlow_twins_terms(x, x)
        >>> bool(invariance < 1e-3)
        True
    """
    _check_pair(projection, target, eps)
    if detach_target:
        # The target embedding is a fixed view for the projector: stopping its
        # gradient keeps the encoder from chasing the projection (stability, as
        # in TD-MPC2; the paper's text around eq:bt_loss).
        target = target.detach()
    dim = projection.shape[-1]
    # At least float32, also under autocast: the correlation is a sum of N products.
    dtype = torch.promote_types(torch.promote_types(projection.dtype, target.dtype), torch.float32)
    with torch.autocast(device_type=projection.device.type, enabled=False):
        # (N, E)
        k_hat = _standardise(projection.reshape(-1, dim).to(dtype), eps)
        e_hat = _standardise(target.reshape(-1, dim).to(dtype), eps)
        n = k_hat.shape[0]
        # (E, E)
        correlation = k_hat.T @ e_hat / n
    diagonal = torch.diagonal(correlation)
    invariance = (1 - diagonal).pow(2).sum()
    redundancy = correlation.pow(2).sum() - diagonal.pow(2).sum()
    return invariance, redundancy


def barlow_twins_loss(
    projection: torch.Tensor,
    target: torch.Tensor,
    *,
    redundancy_weight: float = 5e-4,
    eps: float = 1e-5,
    detach_target: bool = True,
) -> torch.Tensor:
    """Barlow Twins redundancy-reduction loss of R2-Dreamer (``eq:bt_loss``, Eq. 5).

    All leading dimensions are flattened to ``N`` samples. Each feature is
    standardised over the samples, ``x_hat = (x - mean) / (std + eps)`` (``std``
    unbiased, as :func:`torch.std` by default), the cross-correlation is
    ``C = k_hat^T e_hat / N`` (``[D, D]``) and the loss is

    ``sum_i (1 - C_ii)^2 + redundancy_weight * sum_{i != j} C_ij^2``.

    In R2-Dreamer ``projection`` is ``k_t = W [z_t; h_t]`` and ``target`` the image
    embedding ``e_t``, over all ``B*T`` steps of a batch. The paper uses
    ``eps=1e-5``; the authors' code uses ``1e-8``.

    Args:
        projection (torch.Tensor): ``k_t``, shape ``[..., D]``.
        target (torch.Tensor): ``e_t``, shape ``[..., D]`` with the same number of
            samples ``N`` (at least 2).
        redundancy_weight (float, optional): ``alpha``, the weight of the
            off-diagonal term. Defaults to ``5e-4``.
        eps (float, optional): Added to the per-feature std. Defaults to ``1e-5``.
        detach_target (bool, optional): Stop the gradient into ``target``.
            Defaults to ``True``.

    Returns:
        The scalar loss (float32, or float64 for float64 inputs).

    Raises:
        ValueError: if the feature sizes differ, ``D < 1``, the sample counts
            differ, ``N < 2``, ``eps`` is not > 0 or ``redundancy_weight`` not >= 0.
        TypeError: if an input is not a floating-point tensor.

    Examples:
        >>> import torch
        >>> from torchrl_r2.objectives.functional import barlow_twins_loss
        >>> projection = torch.randn(16, 64, 32, requires_grad=True)
        >>> embedding = torch.randn(16, 64, 32, requires_grad=True)
        >>> loss = barlow_twins_loss(projection, embedding)
        >>> loss.shape
        torch.Size([])
        >>> loss.backward()
        >>> embedding.grad is None
        True
    """
    check_number("redundancy_weight", redundancy_weight, low=0)
    invariance, redundancy = barlow_twins_terms(
        projection, target, eps=eps, detach_target=detach_target
    )
    return invariance + redundancy_weight * redundancy
