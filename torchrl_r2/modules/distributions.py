"""Straight-through samples of categoricals: the RSSM's latents and the discrete actions.

Each of the ``S`` categoricals of a latent state has ``K`` classes and is sampled
from its *unimix* distribution ``p = (1 - u) * softmax(l) + u / K`` (``u`` the
uniform mixture, 1% in DreamerV3). The sample's value is a one-hot vector; the
two estimators differ in the gradient they give the logits ``l``:

- ``"gumbel"`` (the authors' code, ``F.gumbel_softmax(hard=True, tau=1)`` of ``log p``):
  value ``one_hot(argmax(log p + g))`` with ``g`` i.i.d. Gumbel(0, 1), gradient the
  Jacobian of ``softmax(log p + g)``;
- ``"probs"`` (DreamerV3 and TorchRL's ``RSSMPriorV3`` / ``RSSMPosteriorV3``): value
  a sample of ``p`` by inverse CDF, gradient the Jacobian of ``p`` (``one_hot + p - sg(p)``).

Both values are distributed as ``p``. :data:`STRAIGHT_THROUGH` names them; each
pairs the sampler with the noise it consumes, so that a rollout can draw the noise
of all its steps at once. Shape letters: ``S`` categoricals, ``K`` classes.

The discrete actor's policies (:class:`UnimixOneHotCategorical` and its
multi-discrete sibling :class:`MultiUnimixOneHotCategorical`) sample with the same
Gumbel estimator, as the authors' code does.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import torch
from torch.distributions import Distribution, constraints

from torchrl_r2.modules.scalars import scalar_like

__all__ = [
    "MultiUnimixOneHotCategorical",
    "STRAIGHT_THROUGH",
    "StraightThrough",
    "UnimixOneHotCategorical",
    "gumbel_noise",
    "straight_through_gumbel",
    "straight_through_probs",
    "uniform_noise",
    "unimix_log_probs",
]


def unimix_log_probs(logits: torch.Tensor, unimix: float = 0.0) -> torch.Tensor:
    """Log-probabilities of ``p = (1 - unimix) * softmax(logits) + unimix / K`` over the last dim.

    ``unimix=0`` gives ``log_softmax(logits)`` (finite wherever the logits are, unlike
    ``log(softmax(logits))``, which underflows to ``-inf``). With ``unimix > 0`` every
    probability is at least ``unimix / K``, so the logarithm of the mixture is finite.

    Args:
        logits (torch.Tensor): ``[..., K]``.
        unimix (float, optional): Uniform mixture in ``[0, 1)``. Defaults to ``0.0``.

    Returns:
        ``[..., K]`` log-probabilities, in the logits' dtype.

    Examples:
        >>> import torch
        >>> from torchrl_r2.modules.distributions import unimix_log_probs
        >>> unimix_log_probs(torch.tensor([0.0, -200.0]), 0.01).exp()
        tensor([0.9950, 0.0050])
    """
    if unimix == 0:
        return logits.log_softmax(-1)
    probs = logits.softmax(-1)
    # unimix / K + (1 - unimix) * p in one op (the constant as a tensor: no conversion kernel on CPU)
    return torch.add(scalar_like(unimix / logits.shape[-1], probs), probs, alpha=1 - unimix).log()


def gumbel_noise(shape: Sequence[int], *, device: torch.device | str | None = None) -> torch.Tensor:
    """I.i.d. Gumbel(0, 1) samples ``-log(-log(U))`` of ``shape`` (float32), one per class.

    ``U`` is uniform and kept above the smallest normal float, so the samples are
    finite (between about ``-4.5`` and ``16.6``).

    Examples:
        >>> import torch
        >>> from torchrl_r2.modules.distributions import gumbel_noise
        >>> gumbel_noise((2, 3, 4)).shape
        torch.Size([2, 3, 4])
    """
    uniform = torch.rand(tuple(shape), device=device).clamp_min_(torch.finfo(torch.float32).tiny)
    return -(-uniform.log()).log()


def uniform_noise(shape: Sequence[int], *, device: torch.device | str | None = None) -> torch.Tensor:
    """One uniform sample per categorical for logits of ``shape`` ``[..., S, K]``: ``[..., S]``.

    Examples:
        >>> from torchrl_r2.modules.distributions import uniform_noise
        >>> uniform_noise((2, 3, 4)).shape
        torch.Size([2, 3])
    """
    return torch.rand(tuple(shape)[:-1], device=device)


_AT_LEAST_FLOAT32: dict[torch.dtype, torch.dtype] = {}


def _at_least_float32(dtype: torch.dtype) -> torch.dtype:
    """``torch.promote_types(dtype, torch.float32)``, looked up once per dtype (a sample runs every step)."""
    promoted = _AT_LEAST_FLOAT32.get(dtype)
    if promoted is None:
        promoted = _AT_LEAST_FLOAT32[dtype] = torch.promote_types(dtype, torch.float32)
    return promoted


def _one_hot(index: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    # (..., K): 1 at ``index`` (shape [...]), 0 elsewhere
    return torch.zeros_like(like).scatter_(-1, index.unsqueeze(-1), 1.0)


class _OneHotStraightThrough(torch.autograd.Function):
    """``one_hot(index) + (soft - sg(soft))`` in one step: the one-hot's value, ``soft``'s gradient.

    The sum's value is exactly the one-hot (``soft - sg(soft)`` is zero) and its
    gradient with respect to ``soft`` is the identity; written out it costs a
    subtraction and an addition forward and their backward, per sample.
    """

    @staticmethod
    def forward(soft: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
        return _one_hot(index, soft)

    @staticmethod
    def setup_context(ctx, inputs, output) -> None:
        ctx.mark_non_differentiable(inputs[1])

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> tuple[torch.Tensor, None]:
        return grad, None


def _straight_through(soft: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """The one-hot of ``index`` carrying ``soft``'s gradient (straight-through)."""
    if not (torch.is_grad_enabled() and soft.requires_grad):
        return _one_hot(index, soft)
    if torch.compiler.is_compiling():
        # Traced code (torch.compile, the rollout's scan) gets the written-out sum, which it fuses.
        return _one_hot(index, soft) + (soft - soft.detach())
    return _OneHotStraightThrough.apply(soft, index)


def straight_through_gumbel(
    logits: torch.Tensor, unimix: float = 0.0, noise: torch.Tensor | None = None
) -> torch.Tensor:
    """Gumbel-softmax straight-through sample (tau 1) of the unimix categorical (the authors' estimator).

    With ``p`` the unimix distribution (:func:`unimix_log_probs`) and ``g`` Gumbel
    noise, the value is exactly ``one_hot(argmax(log p + g))`` and the gradient with
    respect to ``logits`` is that of ``softmax(log p + g)``. The mixture enters
    before the noise. Computed in at least float32; returned in the logits' dtype.

    Args:
        logits (torch.Tensor): ``[..., S, K]`` raw logits.
        unimix (float, optional): Uniform mixture. Defaults to ``0.0``.
        noise (torch.Tensor, optional): ``[..., S, K]`` Gumbel(0, 1) samples;
            drawn with :func:`gumbel_noise` when ``None``.

    Returns:
        ``[..., S, K]`` one-hot samples carrying the straight-through gradient.

    Examples:
        >>> import torch
        >>> from torchrl_r2.modules.distributions import straight_through_gumbel
        >>> logits = torch.zeros(2, 3, requires_grad=True)
        >>> straight_through_gumbel(logits, 0.01, noise=torch.tensor([[0.0, 1.0, 0.0], [2.0, 0.0, 0.0]]))
        tensor([[0., 1., 0.],
                [1., 0., 0.]], grad_fn=<_OneHotStraightThroughBackward>)
    """
    dtype = _at_least_float32(logits.dtype)
    # (..., S, K)
    scores = unimix_log_probs(logits.to(dtype), unimix)
    scores = scores + (gumbel_noise(scores.shape, device=scores.device) if noise is None else noise.to(dtype))
    if not (torch.is_grad_enabled() and scores.requires_grad):
        # No gradient to carry (imagination, acting): the value alone, without the softmax.
        return _one_hot(scores.argmax(-1), scores).to(logits.dtype)
    soft = scores.softmax(-1)
    # ``one_hot + soft - sg(soft)``: the value is exactly the one-hot, the gradient that of ``soft``.
    return _straight_through(soft, scores.argmax(-1)).to(logits.dtype)


def straight_through_probs(
    logits: torch.Tensor, unimix: float = 0.0, noise: torch.Tensor | None = None
) -> torch.Tensor:
    """DreamerV3's straight-through sample: a one-hot of ``p`` with the gradient of ``p`` itself.

    The class is drawn by inverse CDF, the first class whose cumulative
    probability reaches the uniform ``noise``; the value is exactly that one-hot
    and the gradient with respect to ``logits`` is the Jacobian of ``p`` (the
    estimator of TorchRL's ``RSSMPriorV3`` / ``RSSMPosteriorV3``). Computed in at
    least float32; returned in the logits' dtype.

    Args:
        logits (torch.Tensor): ``[..., S, K]`` raw logits.
        unimix (float, optional): Uniform mixture. Defaults to ``0.0``.
        noise (torch.Tensor, optional): ``[..., S]`` uniform samples in ``[0, 1)``;
            drawn with :func:`uniform_noise` when ``None``.

    Returns:
        ``[..., S, K]`` one-hot samples carrying the straight-through gradient.

    Examples:
        >>> import torch
        >>> from torchrl_r2.modules.distributions import straight_through_probs
        >>> straight_through_probs(torch.zeros(1, 4), noise=torch.tensor([0.6]))
        tensor([[0., 0., 1., 0.]])
    """
    dtype = _at_least_float32(logits.dtype)
    # (..., S, K)
    probs = unimix_log_probs(logits.to(dtype), unimix).exp()
    if noise is None:
        noise = uniform_noise(probs.shape, device=probs.device)
    # (..., S): number of classes whose cumulative probability the uniform passes
    index = (noise.to(dtype).unsqueeze(-1) > probs.cumsum(-1)).sum(-1).clamp_max(probs.shape[-1] - 1)
    return _straight_through(probs, index).to(logits.dtype)


class StraightThrough(NamedTuple):
    """A straight-through estimator: its sampler and the noise the sampler consumes.

    Attributes:
        sample (callable): ``(logits [..., S, K], unimix, noise) -> one-hot [..., S, K]``.
        noise (callable): ``(logits shape, *, device) -> noise`` for ``sample``.
    """

    sample: Callable[[torch.Tensor, float, torch.Tensor | None], torch.Tensor]
    noise: Callable[..., torch.Tensor]


#: ``R2DreamerConfig.straight_through`` name -> estimator.
STRAIGHT_THROUGH: dict[str, StraightThrough] = {
    "gumbel": StraightThrough(straight_through_gumbel, gumbel_noise),
    "probs": StraightThrough(straight_through_probs, uniform_noise),
}


class UnimixOneHotCategorical(Distribution):
    """One-hot categorical with a uniform mixture, sampled with the Gumbel straight-through estimator.

    The DreamerV3 discrete policy (the ``onehot`` actor distribution of the authors'
    ``distributions.py``): probabilities ``p = (1 - unimix) * softmax(l) +
    unimix / K`` over the last dim of the raw logits ``l``. Samples are float one-hot
    vectors.

    - :meth:`rsample` is :func:`straight_through_gumbel` (the estimator of the RSSM's
      latents and of the authors' code): value ``one_hot(argmax(log p + g))``,
      gradient that of ``softmax(log p + g)``; :meth:`sample` is the same without a
      graph.
    - :attr:`mode` (the deterministic action) is ``one_hot(argmax p)`` with the
      gradient of ``p`` (straight-through argmax).
    - :meth:`log_prob` of a one-hot ``a`` is ``sum(a * log p)``; :meth:`entropy` is
      ``-sum(p * log p)``. Both are computed in at least float32.

    Args:
        logits (torch.Tensor): ``[..., K]`` raw logits.
        unimix (float, optional): Uniform mixture in ``[0, 1)``. Defaults to ``0.01``.

    Examples:
        >>> import torch
        >>> from torchrl_r2.modules.distributions import UnimixOneHotCategorical
        >>> policy = UnimixOneHotCategorical(torch.tensor([[0.0, 3.0, -200.0]]))
        >>> policy.mode, policy.sample().sum(-1)
        (tensor([[0., 1., 0.]]), tensor([1.]))
        >>> policy.log_prob(torch.tensor([[0.0, 0.0, 1.0]])).exp()  # the 1% mixture's floor: 0.01 / 3
        tensor([0.0033])
    """

    arg_constraints: dict = {}
    support = constraints.one_hot
    has_rsample = True

    def __init__(self, logits: torch.Tensor, unimix: float = 0.01):
        if not 0 <= unimix < 1:
            raise ValueError(f"unimix must be in [0, 1), got {unimix}.")
        self.logits = logits
        self.unimix = unimix
        # (..., K) log p, in at least float32
        self.log_probs = unimix_log_probs(logits.to(torch.promote_types(logits.dtype, torch.float32)), unimix)
        super().__init__(logits.shape[:-1], logits.shape[-1:], validate_args=False)

    @property
    def probs(self) -> torch.Tensor:
        """``[..., K]`` the mixed probabilities ``p``."""
        return self.log_probs.exp()

    def rsample(self, sample_shape: Sequence[int] = ()) -> torch.Tensor:
        """``[*sample_shape, ..., K]`` one-hot samples carrying the Gumbel straight-through gradient."""
        logits = self.logits.expand(*sample_shape, *self.logits.shape)
        return straight_through_gumbel(logits, self.unimix)

    def sample(self, sample_shape: Sequence[int] = ()) -> torch.Tensor:
        """The values of :meth:`rsample`, without a graph."""
        with torch.no_grad():
            return self.rsample(sample_shape)

    def log_prob(self, value: torch.Tensor) -> torch.Tensor:
        """``[...]`` log-probability of the one-hot ``value`` ``[..., K]``."""
        return (value * self.log_probs).sum(-1)

    def entropy(self) -> torch.Tensor:
        """``[...]`` entropy of the mixed distribution."""
        return -(self.probs * self.log_probs).sum(-1)

    @property
    def mode(self) -> torch.Tensor:
        """``[..., K]`` one-hot of the most likely class, with the straight-through gradient of ``p``."""
        probs = self.probs
        return _straight_through(probs, probs.argmax(-1))

    @property
    def deterministic_sample(self) -> torch.Tensor:
        """The :attr:`mode` (what ``ExplorationType.DETERMINISTIC`` acts with)."""
        return self.mode


class MultiUnimixOneHotCategorical(Distribution):
    """Independent :class:`UnimixOneHotCategorical` s over consecutive slices of the last dim.

    The multi-discrete policy (the reference's ``multi_onehot``): sub-action ``i``
    is a one-hot over ``sizes[i]`` classes, and the action is their concatenation
    ``[..., sum(sizes)]``. :meth:`log_prob` and :meth:`entropy` are the sums over the
    sub-actions; samples and the mode are concatenated.

    Args:
        logits (torch.Tensor): ``[..., sum(sizes)]`` raw logits.
        sizes (sequence of int): Classes of each sub-action.
        unimix (float, optional): Uniform mixture of each sub-action. Defaults to ``0.01``.

    Examples:
        >>> import torch
        >>> from torchrl_r2.modules.distributions import MultiUnimixOneHotCategorical
        >>> policy = MultiUnimixOneHotCategorical(torch.zeros(4, 5), sizes=(2, 3))
        >>> policy.sample().shape, policy.entropy()  # log 2 + log 3 for uniform sub-actions
        (torch.Size([4, 5]), tensor([1.7918, 1.7918, 1.7918, 1.7918]))
    """

    arg_constraints: dict = {}
    has_rsample = True

    def __init__(self, logits: torch.Tensor, sizes: Sequence[int], unimix: float = 0.01):
        self.sizes = tuple(int(size) for size in sizes)
        if logits.shape[-1] != sum(self.sizes):
            raise ValueError(
                f"MultiUnimixOneHotCategorical needs sum(sizes) = {sum(self.sizes)} logits per action "
                f"(sizes {self.sizes}); got shape {list(logits.shape)}."
            )
        self.logits = logits
        self.parts = [UnimixOneHotCategorical(part, unimix) for part in logits.split(self.sizes, -1)]
        super().__init__(logits.shape[:-1], logits.shape[-1:], validate_args=False)

    def _split(self, value: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return value.split(self.sizes, -1)

    def rsample(self, sample_shape: Sequence[int] = ()) -> torch.Tensor:
        """``[*sample_shape, ..., sum(sizes)]`` concatenated straight-through one-hot samples."""
        return torch.cat([part.rsample(sample_shape) for part in self.parts], -1)

    def sample(self, sample_shape: Sequence[int] = ()) -> torch.Tensor:
        """The values of :meth:`rsample`, without a graph."""
        with torch.no_grad():
            return self.rsample(sample_shape)

    def log_prob(self, value: torch.Tensor) -> torch.Tensor:
        """``[...]`` the sum of the sub-actions' log-probabilities."""
        return sum(part.log_prob(piece) for part, piece in zip(self.parts, self._split(value)))

    def entropy(self) -> torch.Tensor:
        """``[...]`` the sum of the sub-actions' entropies."""
        return sum(part.entropy() for part in self.parts)

    @property
    def mode(self) -> torch.Tensor:
        """``[..., sum(sizes)]`` the sub-actions' modes, concatenated."""
        return torch.cat([part.mode for part in self.parts], -1)

    @property
    def deterministic_sample(self) -> torch.Tensor:
        """The :attr:`mode`."""
        return self.mode
