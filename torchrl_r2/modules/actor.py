"""DreamerV3 bounded-normal actor for continuous actions.

TorchRL 0.14.1 ships only :class:`~torchrl.modules.DreamerV3DiscreteActor`; this is its
continuous sibling, following DreamerV3 (Hafner et al., 2023, https://arxiv.org/abs/2301.04104)
and the R2-Dreamer reference implementation (``actor.dist.cont = bounded_normal``).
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

__all__ = ["DreamerV3ContinuousActor"]

# Offset added to the raw std output before the sigmoid (DreamerV3): sigmoid(0 + 2) ~ 0.88.
_STD_SHIFT = 2.0


def _check_positive_int(name: str, value: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        raise TypeError(f"{name} must be an int, got {type(value).__name__} ({value!r}).")
    if value < 1:
        raise ValueError(f"{name} must be a positive int, got {value}.")


class _BoundedNormalNet(nn.Module):
    """DreamerV3 MLP trunk whose ``2A`` outputs become a tanh mean and a sigmoid-bounded std."""

    def __init__(
        self,
        in_features: int,
        action_dim: int,
        depth: int,
        num_cells: int,
        min_std: float,
        max_std: float,
        outscale: float,
        norm_eps: float,
        device: torch.device | str | None,
    ):
        super().__init__()
        self.in_features = in_features
        self.min_std = min_std
        self.max_std = max_std
        self.mlp = DreamerV3MLP(
            in_features,
            2 * action_dim,
            depth=depth,
            num_cells=num_cells,
            outscale=outscale,
            norm_eps=norm_eps,
            device=device,
        )

    def forward(self, *inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        # (..., F) with F = sum of the input widths, concatenated in in_keys order
        features = inputs[0] if len(inputs) == 1 else torch.cat(inputs, -1)
        if features.shape[-1] != self.in_features:
            raise ValueError(
                f"The actor inputs concatenate to {features.shape[-1]} features, but in_features="
                f"{self.in_features}; input shapes were {[tuple(x.shape) for x in inputs]}."
            )
        # (..., 2A), kept in float32 under autocast like TorchRL's discrete actor
        head = self.mlp(features).float()
        # (..., A), (..., A)
        mu, raw_std = head.chunk(2, dim=-1)
        # (..., A)
        loc = mu.tanh()
        # (..., A), in [min_std, max_std]
        scale = (self.max_std - self.min_std) * torch.sigmoid(raw_std + _STD_SHIFT) + self.min_std
        return loc, scale


class DreamerV3ContinuousActor(ProbabilisticTensorDictSequential):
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
        depth (int, optional): Number of hidden layers. Defaults to ``3``.
        num_cells (int, optional): Width of each hidden layer (``units``). Defaults to ``256``.
        min_std (float, optional): Lower std bound, ``0 < min_std < max_std``.
            Defaults to ``0.1``.
        max_std (float, optional): Upper std bound. Defaults to ``1.0``.
        outscale (float, optional): Non-negative scale of the output layer's initial weight.
            Defaults to ``0.01``.
        norm_eps (float, optional): RMS normalization epsilon. Defaults to ``1e-4``.
        in_keys (list of NestedKey or None, optional): Input keys, concatenated in order.
            Defaults to ``["state", "belief"]`` when ``None``.
        action_key (NestedKey, optional): Written action, shape ``(..., A)``.
            Defaults to ``"action"``.
        loc_key (NestedKey, optional): Written mean ``tanh(mu)``, shape ``(..., A)``.
            Defaults to ``"loc"``.
        scale_key (NestedKey, optional): Written std, shape ``(..., A)``. Defaults to ``"scale"``.
        return_log_prob (bool, optional): Also write the action's log-probability, shape
            ``(...)``. Defaults to ``False``.
        log_prob_key (NestedKey, optional): Log-probability key.
            Defaults to ``"action_log_prob"``.
        device (torch.device or str or None, optional): Initial parameter device.
            Defaults to ``None``.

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
        depth: int = 3,
        num_cells: int = 256,
        min_std: float = 0.1,
        max_std: float = 1.0,
        outscale: float = 0.01,
        norm_eps: float = 1e-4,
        in_keys: Sequence[NestedKey] | None = None,
        action_key: NestedKey = "action",
        loc_key: NestedKey = "loc",
        scale_key: NestedKey = "scale",
        return_log_prob: bool = False,
        log_prob_key: NestedKey = "action_log_prob",
        device: torch.device | str | None = None,
    ):
        for name, value in (
            ("in_features", in_features),
            ("action_dim", action_dim),
            ("depth", depth),
            ("num_cells", num_cells),
        ):
            _check_positive_int(name, value)
        if not 0 < min_std < max_std:
            raise ValueError(
                f"Expected 0 < min_std < max_std, got min_std={min_std} and max_std={max_std}."
            )
        if not outscale >= 0:
            raise ValueError(f"outscale must be non-negative, got {outscale}.")
        if not norm_eps > 0:
            raise ValueError(f"norm_eps must be positive, got {norm_eps}.")
        in_keys = list(in_keys) if in_keys is not None else ["state", "belief"]
        if not in_keys:
            raise ValueError("in_keys must name at least one input key, got an empty sequence.")
        super().__init__(
            TensorDictModule(
                _BoundedNormalNet(
                    in_features,
                    action_dim,
                    depth,
                    num_cells,
                    min_std,
                    max_std,
                    outscale,
                    norm_eps,
                    device,
                ),
                in_keys=in_keys,
                out_keys=[loc_key, scale_key],
            ),
            ProbabilisticTensorDictModule(
                in_keys={"loc": loc_key, "scale": scale_key},
                out_keys=[action_key],
                distribution_class=IndependentNormal,
                default_interaction_type=InteractionType.RANDOM,
                return_log_prob=return_log_prob,
                log_prob_key=log_prob_key,
            ),
        )
