"""DreamerV3 actors: bounded normal for continuous actions, unimix one-hot for discrete ones.

TorchRL 0.14.1 ships only :class:`~torchrl.modules.DreamerV3DiscreteActor`.
:class:`DreamerV3ContinuousActor` is its continuous sibling, following DreamerV3
(Hafner et al., 2023, https://arxiv.org/abs/2301.04104) and the R2-Dreamer reference
implementation (``actor.dist.cont = bounded_normal``). :class:`DreamerV3OneHotActor`
replaces TorchRL's discrete actor (the reference's ``onehot`` and ``multi_onehot``);
its docstring says why. Both are a :class:`DreamerV3Actor`: one trunk, the policy its
output parameterises.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import (
    InteractionType,
    ProbabilisticTensorDictModule,
    ProbabilisticTensorDictSequential,
    TensorDictModule,
)
from tensordict.utils import NestedKey
from torch import nn
from torchrl.modules import DreamerV3MLP, IndependentNormal

from torchrl_r2.modules.distributions import MultiUnimixOneHotCategorical, UnimixOneHotCategorical
from torchrl_r2.modules.scalars import scalar_like

__all__ = ["DreamerV3Actor", "DreamerV3ContinuousActor", "DreamerV3OneHotActor"]

# Offset added to the raw std output before the sigmoid (DreamerV3): sigmoid(0 + 2) ~ 0.88.
_STD_SHIFT = 2.0


def _check_positive_int(name: str, value: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        raise TypeError(f"{name} must be an int, got {type(value).__name__} ({value!r}).")
    if value < 1:
        raise ValueError(f"{name} must be a positive int, got {value}.")


class _ActorNet(nn.Module):
    """DreamerV3 MLP trunk over the concatenated inputs; subclasses turn its output into parameters."""

    def __init__(
        self,
        in_features: int,
        out_features: int,
        depth: int,
        num_cells: int,
        outscale: float,
        norm_eps: float,
        device: torch.device | str | None,
    ):
        super().__init__()
        self.in_features = in_features
        self.mlp = DreamerV3MLP(
            in_features,
            out_features,
            depth=depth,
            num_cells=num_cells,
            outscale=outscale,
            norm_eps=norm_eps,
            device=device,
        )

    def head(self, inputs: tuple[torch.Tensor, ...]) -> torch.Tensor:
        """The trunk's output for ``inputs`` (concatenated in in_keys order), in float32."""
        # (..., F) with F = sum of the input widths, concatenated in in_keys order
        features = inputs[0] if len(inputs) == 1 else torch.cat(inputs, -1)
        if features.shape[-1] != self.in_features:
            raise ValueError(
                f"The actor inputs concatenate to {features.shape[-1]} features, but in_features="
                f"{self.in_features}; input shapes were {[tuple(x.shape) for x in inputs]}."
            )
        # kept in float32 under autocast like TorchRL's discrete actor
        return self.mlp(features).float()


class _BoundedNormalNet(_ActorNet):
    """The trunk's ``2A`` outputs become a tanh mean and a sigmoid-bounded std."""

    def __init__(self, in_features: int, action_dim: int, *, min_std: float, max_std: float, **trunk):
        super().__init__(in_features, 2 * action_dim, **trunk)
        self.min_std = min_std
        self.max_std = max_std

    def forward(self, *inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        # (..., 2A)
        head = self.head(inputs)
        # (..., A), (..., A)
        mu, raw_std = head.chunk(2, dim=-1)
        # (..., A)
        loc = mu.tanh()
        # (..., A), in [min_std, max_std]
        # min + (max - min) * sigmoid(s + 2), the constants as tensors (no conversion kernels on CPU)
        squashed = torch.sigmoid(raw_std + scalar_like(_STD_SHIFT, raw_std))
        scale = torch.add(scalar_like(self.min_std, squashed), squashed, alpha=self.max_std - self.min_std)
        return loc, scale


class _LogitsNet(_ActorNet):
    """The trunk's outputs are the raw logits of the one-hot policy."""

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        # (..., sum of the class counts)
        return self.head(inputs)


class DreamerV3Actor(ProbabilisticTensorDictSequential):
    """Base of the DreamerV3 actors: a trunk over the concatenated inputs, and the policy its output parameterises.

    A :class:`~tensordict.nn.TensorDictModule` runs the trunk (``depth`` x [Linear ->
    RMSNorm -> SiLU], then a Linear whose weight is scaled by ``outscale``; its output in
    float32) on ``in_keys`` and writes the distribution's parameters; a
    :class:`~tensordict.nn.ProbabilisticTensorDictModule` samples the action from them,
    at random by default (it follows :func:`~torchrl.envs.set_exploration_type`). The
    subclasses say which parameters and which distribution:
    :class:`DreamerV3ContinuousActor` and :class:`DreamerV3OneHotActor`.

    Args:
        make_net (callable): ``make_net(trunk) -> nn.Module``, the subclass's network,
            built with the trunk's keywords (``depth``, ``num_cells``, ``outscale``,
            ``norm_eps``, ``device``) after they are checked.
        params (dict): The distribution's keyword -> the key its parameter is written to.
        distribution_class (type): The policy distribution.
        distribution_kwargs (dict, optional): Its other keywords. Defaults to none.

    Keyword Args:
        in_features (int): Sum of the flattened ``in_keys`` widths (``F = S*K + D``).
        depth (int, optional): Number of hidden layers. Defaults to ``3``.
        num_cells (int, optional): Width of each hidden layer (``units``). Defaults to ``256``.
        outscale (float, optional): Non-negative scale of the output layer's initial weight.
            Defaults to ``0.01``.
        norm_eps (float, optional): RMS normalization epsilon. Defaults to ``1e-4``.
        in_keys (list of NestedKey or None, optional): Input keys, concatenated in order.
            Defaults to ``["state", "belief"]`` when ``None``.
        action_key (NestedKey, optional): Written action. Defaults to ``"action"``.
        return_log_prob (bool, optional): Also write the action's log-probability, shape
            ``(...)``. Defaults to ``False``.
        log_prob_key (NestedKey, optional): Log-probability key. Defaults to ``"action_log_prob"``.
        device (torch.device or str or None, optional): Initial parameter device.
            Defaults to ``None``.

    Examples:
        >>> from torchrl_r2.modules import DreamerV3ContinuousActor, DreamerV3OneHotActor
        >>> issubclass(DreamerV3ContinuousActor, DreamerV3Actor), issubclass(DreamerV3OneHotActor, DreamerV3Actor)
        (True, True)
    """

    def __init__(
        self,
        make_net,
        params: dict[str, NestedKey],
        distribution_class: type,
        distribution_kwargs: dict | None = None,
        *,
        in_features: int,
        depth: int = 3,
        num_cells: int = 256,
        outscale: float = 0.01,
        norm_eps: float = 1e-4,
        in_keys: Sequence[NestedKey] | None = None,
        action_key: NestedKey = "action",
        return_log_prob: bool = False,
        log_prob_key: NestedKey = "action_log_prob",
        device: torch.device | str | None = None,
    ):
        for name, value in (("in_features", in_features), ("depth", depth), ("num_cells", num_cells)):
            _check_positive_int(name, value)
        if not outscale >= 0:
            raise ValueError(f"outscale must be non-negative, got {outscale}.")
        if not norm_eps > 0:
            raise ValueError(f"norm_eps must be positive, got {norm_eps}.")
        in_keys = list(in_keys) if in_keys is not None else ["state", "belief"]
        if not in_keys:
            raise ValueError("in_keys must name at least one input key, got an empty sequence.")
        net = make_net(
            {"depth": depth, "num_cells": num_cells, "outscale": outscale, "norm_eps": norm_eps, "device": device}
        )
        super().__init__(
            TensorDictModule(net, in_keys=in_keys, out_keys=list(params.values())),
            ProbabilisticTensorDictModule(
                in_keys=params,
                out_keys=[action_key],
                distribution_class=distribution_class,
                distribution_kwargs=distribution_kwargs or {},
                default_interaction_type=InteractionType.RANDOM,
                return_log_prob=return_log_prob,
                log_prob_key=log_prob_key,
            ),
        )


class DreamerV3ContinuousActor(DreamerV3Actor):
    """DreamerV3 bounded-normal policy over stochastic state and belief.

    An RMS-normalized SiLU MLP (``depth`` x [Linear -> RMSNorm -> SiLU], then one Linear to ``2A``
    whose weight is scaled by ``outscale`` after the truncated-normal init) maps the concatenated
    inputs to ``mu`` and ``s``. The policy is ``Independent(Normal(tanh(mu), std), 1)`` with
    ``std = (max_std - min_std) * sigmoid(s + 2) + min_std`` (the reference's ``bounded_normal``).
    Samples are neither squashed nor clipped, so they can leave ``[-1, 1]``; the environment (or
    the RSSM input) clips them. ``log_prob`` and the analytic ``entropy`` are summed over the action
    dimensions. Sampling is random by default and follows
    :func:`~torchrl.envs.set_exploration_type`; the deterministic / mode action is ``tanh(mu)``.
    The head output is cast to float32 under autocast, as in TorchRL's discrete actor.

    Reference: Hafner et al., DreamerV3 (2023), https://arxiv.org/abs/2301.04104.

    .. note::
        The inputs are concatenated in ``in_keys`` order, ``[state, belief]`` by default as in
        the reference's ``feat``. TorchRL's :class:`~torchrl.modules.DreamerV3DiscreteActor`
        concatenates belief first, so weights do not transfer between the two without permuting
        the first layer's input columns.

    Args:
        in_features (int): Sum of the flattened ``in_keys`` widths (``F = S*K + D``).
        action_dim (int): Number of action dimensions ``A``.

    Keyword Args:
        min_std (float, optional): Lower std bound, ``0 < min_std < max_std``.
            Defaults to ``0.1``.
        max_std (float, optional): Upper std bound. Defaults to ``1.0``.
        loc_key (NestedKey, optional): Written mean ``tanh(mu)``, shape ``(..., A)``.
            Defaults to ``"loc"``.
        scale_key (NestedKey, optional): Written std, shape ``(..., A)``. Defaults to ``"scale"``.
        **shared: The trunk's and the keys' keywords of :class:`DreamerV3Actor` (``depth``,
            ``num_cells``, ``outscale``, ``norm_eps``, ``in_keys``, ``action_key`` (the
            action, shape ``(..., A)``), ``return_log_prob``, ``log_prob_key``, ``device``).

    Keys read: ``in_keys`` with shapes ``(..., F_i)``. Keys written: ``loc_key``, ``scale_key``,
    ``action_key`` (and ``log_prob_key`` when ``return_log_prob``).

    Returns:
        The input TensorDict with the written keys; :meth:`get_dist` returns the
        :class:`~torchrl.modules.IndependentNormal` policy distribution.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.envs import ExplorationType, set_exploration_type
        >>> from torchrl_r2.modules import DreamerV3ContinuousActor
        >>> actor = DreamerV3ContinuousActor(12, 3, depth=2, num_cells=32)
        >>> data = TensorDict({"state": torch.randn(4, 8), "belief": torch.randn(4, 4)}, [4])
        >>> actor(data)["action"].shape
        torch.Size([4, 3])
        >>> with set_exploration_type(ExplorationType.DETERMINISTIC):
        ...     torch.equal(actor(data)["action"], data["loc"])
        True
        >>> distribution = actor.get_dist(data)
        >>> distribution.log_prob(data["action"]).shape, distribution.entropy().shape
        (torch.Size([4]), torch.Size([4]))
    """

    def __init__(
        self,
        in_features: int,
        action_dim: int,
        *,
        min_std: float = 0.1,
        max_std: float = 1.0,
        loc_key: NestedKey = "loc",
        scale_key: NestedKey = "scale",
        **shared,
    ):
        if not 0 < min_std < max_std:
            raise ValueError(f"Expected 0 < min_std < max_std, got min_std={min_std} and max_std={max_std}.")
        _check_positive_int("action_dim", action_dim)
        super().__init__(
            lambda trunk: _BoundedNormalNet(in_features, action_dim, min_std=min_std, max_std=max_std, **trunk),
            {"loc": loc_key, "scale": scale_key},
            IndependentNormal,
            in_features=in_features,
            **shared,
        )


class DreamerV3OneHotActor(DreamerV3Actor):
    """DreamerV3 one-hot categorical policy over stochastic state and belief (discrete actions).

    The trunk of :class:`DreamerV3ContinuousActor` (``depth`` x [Linear -> RMSNorm ->
    SiLU], then a Linear to the logits, its weight scaled by ``outscale``) maps
    ``[state, belief]`` to raw logits. With ``num_actions`` an int the policy is a
    :class:`~torchrl_r2.modules.distributions.UnimixOneHotCategorical` over that many
    actions; with a sequence of class counts it is a
    :class:`~torchrl_r2.modules.distributions.MultiUnimixOneHotCategorical`
    (independent sub-actions, concatenated one-hots, log-probabilities and entropies
    summed). Either way: 1% unimix, float one-hot samples with the Gumbel
    straight-through gradient (the estimator of the RSSM's latents and of the
    authors' code), the mode (one-hot of the argmax) under
    ``ExplorationType.DETERMINISTIC``, and the analytic entropy of the mixed
    categorical (the authors' ``onehot`` distribution, ``distributions.py``).

    Why not TorchRL's :class:`~torchrl.modules.DreamerV3DiscreteActor`: its samples
    use DreamerV3's ``one_hot + p - sg(p)`` estimator, not the authors' Gumbel one;
    its mode and samples are ``int64`` (and the mode is not one-hot when two logits
    tie), while the RSSM and replay take float actions; it concatenates belief
    before state, unlike the continuous actor and the reference's ``feat``; and it
    has no multi-discrete form.

    Args:
        in_features (int): Sum of the flattened ``in_keys`` widths (``F = S*K + D``).
        num_actions (int or sequence of int): Actions ``A`` of a single categorical,
            or the class counts of the sub-actions (the action is ``sum`` wide).

    Keyword Args:
        unimix (float, optional): Uniform mixture in ``[0, 1)``. Defaults to ``0.01``.
        logits_key (NestedKey, optional): Written raw logits ``(..., A)``. Defaults to ``"logits"``.
        **shared: The trunk's and the keys' keywords of :class:`DreamerV3Actor` (``depth``,
            ``num_cells``, ``outscale``, ``norm_eps``, ``in_keys``, ``action_key`` (the
            one-hot action, float ``(..., A)``), ``return_log_prob``, ``log_prob_key``, ``device``).

    Keys read: ``in_keys`` with shapes ``(..., F_i)``. Keys written: ``logits_key``,
    ``action_key`` (and ``log_prob_key`` when ``return_log_prob``).

    Examples:
        >>> from torchrl_r2.modules import DreamerV3OneHotActor
        >>> actor = DreamerV3OneHotActor(12, 4, depth=2, num_cells=32)
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.envs import ExplorationType, set_exploration_type
        >>> data = TensorDict({"state": torch.randn(3, 8), "belief": torch.randn(3, 4)}, [3])
        >>> action = actor(data)["action"]
        >>> action.shape, action.dtype, action.sum(-1).tolist()
        (torch.Size([3, 4]), torch.float32, [1.0, 1.0, 1.0])
        >>> with set_exploration_type(ExplorationType.DETERMINISTIC):
        ...     torch.equal(actor(data)["action"].argmax(-1), data["logits"].argmax(-1))
        True
        >>> DreamerV3OneHotActor(12, (2, 3), depth=1, num_cells=8).get_dist(data).entropy().shape
        torch.Size([3])
    """

    def __init__(
        self,
        in_features: int,
        num_actions: int | Sequence[int],
        *,
        unimix: float = 0.01,
        logits_key: NestedKey = "logits",
        **shared,
    ):
        multi = isinstance(num_actions, Sequence)
        sizes = tuple(num_actions) if multi else (num_actions,)
        if not sizes:
            raise ValueError("num_actions must be an int or a non-empty sequence of class counts, got ().")
        for size in sizes:
            _check_positive_int("num_actions", size)
        if not 0 <= unimix < 1:
            raise ValueError(f"unimix must be in [0, 1), got {unimix}.")
        distribution, options = (
            (MultiUnimixOneHotCategorical, {"sizes": sizes}) if multi else (UnimixOneHotCategorical, {})
        )
        super().__init__(
            lambda trunk: _LogitsNet(in_features, sum(sizes), **trunk),
            {"logits": logits_key},
            distribution,
            {**options, "unimix": unimix},
            in_features=in_features,
            **shared,
        )
        self.action_sizes = sizes
