"""Pure loss functions of R2-Dreamer (no modules, no state).

Shape letters follow ``docs/tensor_shapes.md``: ``N`` samples (``B*T`` in the world
model), ``E`` embedding features, ``P`` prototypes, ``S`` categoricals of ``K``
classes. The defaults of the methods' settings are those of :mod:`torchrl_r2.settings`
(``BarlowTwinsSettings``, ``DreamerProSettings``), read from there.
"""

from __future__ import annotations

import math

import torch

from torchrl_r2.modules.distributions import unimix_log_probs
from torchrl_r2.settings import BarlowTwinsSettings, DreamerProSettings, WorldModelWeights
from torchrl_r2.validation import check_number

__all__ = [
    "barlow_twins_loss",
    "barlow_twins_terms",
    "categorical_kl",
    "kl_terms",
    "info_nce_loss",
    "info_nce_terms",
    "prototype_cross_entropy",
    "sinkhorn_knopp",
]

_BARLOW = BarlowTwinsSettings()
_PRO = DreamerProSettings()
_WEIGHTS = WorldModelWeights()


def _standardise(x: torch.Tensor, eps: float) -> torch.Tensor:
    # (N, E): each feature to zero mean and unit (unbiased) std over the N samples
    return (x - x.mean(0)) / (x.std(0) + eps)


def _check_pair(
    projection: torch.Tensor, target: torch.Tensor, name: str = "barlow_twins_loss", eps: float | None = None
) -> None:
    for entry, value in (("projection", projection), ("target", target)):
        if not isinstance(value, torch.Tensor):
            raise TypeError(f"{name}: {entry} must be a torch.Tensor [..., D]; got {type(value).__name__}.")
    if eps is not None:
        check_number("eps", eps, low=0, strict=True)
    if projection.ndim < 1 or target.ndim < 1:
        raise ValueError(
            f"{name} expects inputs of shape [..., D]; got projection "
            f"{tuple(projection.shape)} and target {tuple(target.shape)}."
        )
    if projection.shape[-1] != target.shape[-1]:
        raise ValueError(
            f"{name} needs the same feature size D for projection and target; "
            f"got projection {tuple(projection.shape)} (D={projection.shape[-1]}) and "
            f"target {tuple(target.shape)} (D={target.shape[-1]})."
        )
    if projection.numel() != target.numel():
        raise ValueError(
            f"{name} needs the same number of samples in projection and target; "
            f"got projection {tuple(projection.shape)} and target {tuple(target.shape)}."
        )
    if projection.shape[-1] < 1:
        raise ValueError(f"{name} needs at least one feature (D >= 1); got projection {tuple(projection.shape)}.")
    n = projection.numel() // projection.shape[-1]
    if n < 2:
        raise ValueError(
            f"{name} needs N >= 2 samples (all leading dimensions flattened); "
            f"got projection {tuple(projection.shape)} (N={n})."
        )
    if not (projection.is_floating_point() and target.is_floating_point()):
        raise TypeError(
            f"{name} expects floating-point inputs; got projection {projection.dtype} and target {target.dtype}."
        )


def barlow_twins_terms(
    projection: torch.Tensor,
    target: torch.Tensor,
    *,
    eps: float = _BARLOW.eps,
    detach_target: bool = True,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Return the unweighted invariance and redundancy terms of Barlow Twins.

    ``invariance = sum_i (1 - C_ii)^2`` and ``redundancy = sum_{i != j} C_ij^2``,
    with ``C`` the cross-correlation matrix of :func:`barlow_twins_loss`. The
    correlation is computed in at least float32, also under autocast.

    Args:
        projection (torch.Tensor): ``k_t``, shape ``[..., D]``.
        target (torch.Tensor): ``e_t``, shape ``[..., D]`` with as many samples.
        eps (float, optional): Added to the per-feature std. Defaults to
            ``BarlowTwinsSettings``'.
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
    _check_pair(projection, target, eps=eps)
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
    redundancy_weight: float = _BARLOW.redundancy_weight,
    eps: float = _BARLOW.eps,
    detach_target: bool = True,
) -> torch.Tensor:
    """Barlow Twins redundancy-reduction loss of R2-Dreamer (``eq:bt_loss``, Eq. 5).

    All leading dimensions are flattened to ``N`` samples. Each feature is
    standardised over the samples, ``x_hat = (x - mean) / (std + eps)`` (``std``
    unbiased, as :func:`torch.std` by default), the cross-correlation is
    ``C = k_hat^T e_hat / N`` (``[D, D]``) and the loss is

    ``sum_i (1 - C_ii)^2 + redundancy_weight * sum_{i != j} C_ij^2``.

    In R2-Dreamer ``projection`` is ``k_t = W [z_t; h_t]`` and ``target`` the image
    embedding ``e_t``, over all ``B*T`` steps of a batch.

    Args:
        projection (torch.Tensor): ``k_t``, shape ``[..., D]``.
        target (torch.Tensor): ``e_t``, shape ``[..., D]`` with the same number of
            samples ``N`` (at least 2).
        redundancy_weight (float, optional): ``alpha``, the weight of the
            off-diagonal term. Defaults to ``BarlowTwinsSettings``'.
        eps (float, optional): Added to the per-feature std. Defaults to
            ``BarlowTwinsSettings``' (the paper's; the authors' code uses ``1e-8``).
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
    invariance, redundancy = barlow_twins_terms(projection, target, eps=eps, detach_target=detach_target)
    return invariance + redundancy_weight * redundancy


def info_nce_terms(
    projection: torch.Tensor, target: torch.Tensor, *, detach_target: bool = True
) -> tuple[torch.Tensor, torch.Tensor]:
    """InfoNCE loss of Dreamer-InfoNCE and the accuracy of its positive pairs.

    All leading dimensions are flattened to ``N`` samples. The logits are the raw
    dot products ``L = k e^T`` (``[N, N]``: no L2 normalisation, no temperature, as
    the authors' code), and the loss is the cross-entropy of each row ``i`` with
    label ``i``: the positive of ``k_i`` is the embedding of the same step, every
    other step of the batch (also the neighbouring steps of the same sequence) is a
    negative. Computed in at least float32, also under autocast.

    Args:
        projection (torch.Tensor): ``k_t``, shape ``[..., E]``.
        target (torch.Tensor): ``e_t``, shape ``[..., E]`` with as many samples.
        detach_target (bool, optional): Stop the gradient into ``target``.
            Defaults to ``True``.

    Returns:
        A pair of scalars ``(loss, accuracy)``; ``accuracy`` (detached) is the
        fraction of rows whose largest logit is the positive.

    Examples:
        >>> import torch
        >>> from torchrl_r2.objectives.functional import info_nce_terms
        >>> x = 10 * torch.eye(8)
        >>> loss, accuracy = info_nce_terms(x, x)
        >>> bool(loss < 1e-3), accuracy.item()
        (True, 1.0)
    """
    _check_pair(projection, target, "info_nce_loss")
    if detach_target:
        # As for Barlow Twins, the embedding is a fixed target of the projection.
        target = target.detach()
    dim = projection.shape[-1]
    dtype = torch.promote_types(torch.promote_types(projection.dtype, target.dtype), torch.float32)
    with torch.autocast(device_type=projection.device.type, enabled=False):
        # (N, N): logit of projection i against embedding j
        logits = projection.reshape(-1, dim).to(dtype) @ target.reshape(-1, dim).to(dtype).T
    labels = torch.arange(logits.shape[0], device=logits.device)
    loss = torch.nn.functional.cross_entropy(logits, labels)
    accuracy = (logits.detach().argmax(-1) == labels).to(dtype).mean()
    return loss, accuracy


def info_nce_loss(projection: torch.Tensor, target: torch.Tensor, *, detach_target: bool = True) -> torch.Tensor:
    """InfoNCE loss between the projection and the embedding of the same steps.

    See :func:`info_nce_terms`: ``mean_i [-L_ii + log sum_j exp(L_ij)]`` with
    ``L = k e^T`` over the ``N`` flattened samples.

    Args:
        projection (torch.Tensor): ``k_t``, shape ``[..., E]``.
        target (torch.Tensor): ``e_t``, shape ``[..., E]``.
        detach_target (bool, optional): Defaults to ``True``.

    Returns:
        The scalar loss.

    Examples:
        >>> import torch
        >>> from torchrl_r2.objectives.functional import info_nce_loss
        >>> round(info_nce_loss(torch.zeros(4, 3), torch.zeros(4, 3)).item(), 4)  # log 4: all logits equal
        1.3863
    """
    return info_nce_terms(projection, target, detach_target=detach_target)[0]


def sinkhorn_knopp(
    scores: torch.Tensor, *, eps: float = _PRO.sinkhorn_eps, iterations: int = _PRO.sinkhorn_iterations
) -> torch.Tensor:
    """Balanced soft assignments of samples to prototypes (SwAV's Sinkhorn-Knopp).

    ``Q = exp(scores / eps)`` is normalised over all ``N * P`` entries, then
    ``iterations`` times each prototype column is rescaled to total mass ``1/P``
    and each sample row to ``1/N``; the result is multiplied by ``N`` so that every
    row is a distribution over the prototypes and the prototypes share the samples
    (nearly) equally. Runs in log space, in at least float32, and carries no
    gradient (the assignments are targets).

    Args:
        scores (torch.Tensor): ``[N, P]`` similarities of ``N`` samples to ``P``
            prototypes (cosines in DreamerPro).
        eps (float, optional): Entropic regularisation. Defaults to
            ``DreamerProSettings.sinkhorn_eps``.
        iterations (int, optional): Normalisation rounds. Defaults to
            ``DreamerProSettings.sinkhorn_iterations``.

    Returns:
        ``[N, P]`` assignments (detached); each row sums to 1.

    Examples:
        >>> import torch
        >>> from torchrl_r2.objectives.functional import sinkhorn_knopp
        >>> q = sinkhorn_knopp(torch.randn(6, 4))
        >>> q.shape, torch.allclose(q.sum(-1), torch.ones(6))
        (torch.Size([6, 4]), True)
    """
    if scores.ndim != 2:
        raise ValueError(f"sinkhorn_knopp expects scores [N, P]; got shape {tuple(scores.shape)}.")
    check_number("eps", eps, low=0, strict=True)
    check_number("iterations", iterations, integer=True, low=1)
    samples, prototypes = scores.shape
    dtype = torch.promote_types(scores.dtype, torch.float32)
    with torch.no_grad(), torch.autocast(device_type=scores.device.type, enabled=False):
        # (N, P): one softmax over every entry
        log_q = (scores.detach().to(dtype) / eps).reshape(-1).log_softmax(0)
        log_q = log_q.reshape(samples, prototypes)
        for _ in range(iterations):
            # each prototype (column) to total mass 1 / P
            log_q = log_q - log_q.logsumexp(0, keepdim=True) - math.log(prototypes)
            # each sample (row) to total mass 1 / N
            log_q = log_q - log_q.logsumexp(1, keepdim=True) - math.log(samples)
        return (log_q + math.log(samples)).exp()


def prototype_cross_entropy(
    scores: torch.Tensor, targets: torch.Tensor, *, temperature: float = _PRO.temperature
) -> torch.Tensor:
    """Cross-entropy of prototype assignments: ``-mean_n sum_p Q_np log softmax(s_n / tau)_p``.

    The SwAV and temporal terms of DreamerPro: ``scores`` are the cosines of one
    view (or of the latent state) with the prototypes, ``targets`` the Sinkhorn
    assignments of the other view (detached). Computed in at least float32.

    Args:
        scores (torch.Tensor): ``[..., P]`` prototype similarities.
        targets (torch.Tensor): ``[..., P]`` assignments (rows summing to 1).
        temperature (float, optional): Softmax temperature ``tau``. Defaults to
            ``DreamerProSettings.temperature``.

    Returns:
        The scalar loss, averaged over the leading dimensions.

    Examples:
        >>> import torch
        >>> from torchrl_r2.objectives.functional import prototype_cross_entropy
        >>> uniform = torch.full((3, 4), 0.25)
        >>> round(prototype_cross_entropy(torch.zeros(3, 4), uniform).item(), 4)  # log 4
        1.3863
    """
    if scores.shape != targets.shape:
        raise ValueError(
            "prototype_cross_entropy needs scores and targets of the same shape [..., P]; got "
            f"{tuple(scores.shape)} and {tuple(targets.shape)}."
        )
    check_number("temperature", temperature, low=0, strict=True)
    dtype = torch.promote_types(scores.dtype, torch.float32)
    with torch.autocast(device_type=scores.device.type, enabled=False):
        # (..., P)
        log_probs = (scores.to(dtype) / temperature).log_softmax(-1)
        return -(targets.detach().to(dtype) * log_probs).sum(-1).mean()


def categorical_kl(p_logits: torch.Tensor, q_logits: torch.Tensor, *, unimix: float = 0.0) -> torch.Tensor:
    """``KL(p || q)`` of ``S`` categoricals, summed over them.

    Per categorical ``sum_k p_k (log p_k - log q_k)``, with ``log p`` the
    :func:`~torchrl_r2.modules.distributions.unimix_log_probs` of the logits:
    ``log_softmax`` for ``unimix=0`` (the raw categoricals, as the authors' code),
    so a class whose probability underflows adds ``0``, not ``0 * -inf = NaN`` as
    ``log(softmax)`` would.

    Args:
        p_logits (torch.Tensor): ``[..., S, K]``.
        q_logits (torch.Tensor): ``[..., S, K]``.
        unimix (float, optional): Uniform mixture of both distributions.
            Defaults to ``0.0``.

    Returns:
        ``[...]``: the KL summed over the ``S`` categoricals.

    Examples:
        >>> import torch
        >>> from torchrl_r2.objectives.functional import categorical_kl
        >>> p = torch.tensor([[0.0, 0.0]])  # one categorical, uniform over 2 classes
        >>> q = torch.tensor([[0.0, -1000.0]])  # log q = (0, -1000): KL = log 0.5 + 500
        >>> round(categorical_kl(p, p).item(), 6), round(categorical_kl(p, q).item(), 3)
        (0.0, 499.307)
    """
    if p_logits.shape != q_logits.shape or p_logits.ndim < 2:
        raise ValueError(
            "categorical_kl needs logits of the same shape [..., S, K]; got "
            f"{tuple(p_logits.shape)} and {tuple(q_logits.shape)}."
        )
    log_p, log_q = unimix_log_probs(p_logits, unimix), unimix_log_probs(q_logits, unimix)
    # (..., S, K) -> (...)
    return (log_p.exp() * (log_p - log_q)).sum((-1, -2))


def kl_terms(
    posterior_logits: torch.Tensor,
    prior_logits: torch.Tensor,
    *,
    free_bits: float = _WEIGHTS.free_bits,
    unimix: float = _WEIGHTS.kl_unimix,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Dynamics and representation terms ``L_dyn``, ``L_rep`` of ``eq:loss_components`` (Eq. 3).

    ``L_dyn = mean max(free_bits, KL(sg(post) || prior))`` trains only the prior
    logits; ``L_rep = mean max(free_bits, KL(post || sg(prior)))`` only the posterior
    logits. Each KL is :func:`categorical_kl`, summed over the ``S`` categoricals
    *before* the clip (``torch.clip`` semantics: no gradient where clipped, per
    ``(b, t)``), then averaged over the leading dims. ``unimix=0`` (the default)
    is the authors' KL of the raw logits; ``0.01`` is DreamerV3's and TorchRL's
    (``torchrl.objectives.categorical_kl_terms``, which takes ``log(softmax)`` and
    gives NaN once a probability underflows without a mixture).

    Args:
        posterior_logits (torch.Tensor): ``[..., S, K]``, e.g. ``[B, T, S, K]``.
        prior_logits (torch.Tensor): ``[..., S, K]``.
        free_bits (float, optional): Lower clip of each summed KL; ``0`` clips
            nothing. Defaults to :class:`~torchrl_r2.settings.WorldModelWeights`'.
        unimix (float, optional): Uniform mixture inside the KL. Defaults to
            :class:`~torchrl_r2.settings.WorldModelWeights`' ``kl_unimix``.

    Returns:
        The scalars ``(dynamics, representation)``.

    Examples:
        >>> import torch
        >>> from torchrl_r2.objectives.functional import kl_terms
        >>> posterior = torch.randn(2, 3, 4, 8, requires_grad=True)
        >>> prior = torch.randn(2, 3, 4, 8, requires_grad=True)
        >>> dynamics, representation = kl_terms(posterior, prior)
        >>> dynamics.backward()
        >>> posterior.grad is None, prior.grad.shape
        (True, torch.Size([2, 3, 4, 8]))
    """
    check_number("free_bits", free_bits, low=0)
    dynamics = categorical_kl(posterior_logits.detach(), prior_logits, unimix=unimix)
    representation = categorical_kl(posterior_logits, prior_logits.detach(), unimix=unimix)
    if free_bits:
        dynamics, representation = dynamics.clamp_min(free_bits), representation.clamp_min(free_bits)
    return dynamics.mean(), representation.mean()
