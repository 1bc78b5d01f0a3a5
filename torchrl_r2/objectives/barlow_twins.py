"""Generic Barlow Twins loss between two embeddings stored in a TensorDict."""
from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule

from torchrl_r2.objectives.functional import barlow_twins_terms
from torchrl_r2.objectives.keys import AcceptedKeysMixin
from torchrl_r2.validation import check_number

__all__ = ["BarlowTwinsLoss"]


class BarlowTwinsLoss(AcceptedKeysMixin, LossModule):
    """Barlow Twins redundancy reduction between two embeddings (``eq:bt_loss``).

    A thin :class:`~torchrl.objectives.LossModule` around
    :func:`~torchrl_r2.objectives.functional.barlow_twins_loss`, for any pair of
    ``[..., D]`` embeddings in a TensorDict (all batch dimensions are samples).
    It holds no network: compute the two views upstream.

    Args:
        redundancy_weight (float, optional): ``alpha``, weight of the
            off-diagonal term. Defaults to ``5e-4``.
        eps (float, optional): Added to the per-feature std. Defaults to ``1e-5``.
        detach_target (bool, optional): Stop the gradient into the target view.
            Defaults to ``True``.

    Keys read: ``projection`` and ``target`` (see :meth:`set_keys`), both
    ``[*batch, D]``.

    Returns (from ``forward``): a TensorDict with the scalar
    ``loss_barlow_twins`` and the detached diagnostics ``invariance``
    (``sum_i (1 - C_ii)^2``) and ``redundancy`` (``sum_{i!=j} C_ij^2``).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_r2.objectives import BarlowTwinsLoss
        >>> loss = BarlowTwinsLoss()
        >>> loss.set_keys(projection=("agent", "k"), target="e")
        >>> td = TensorDict({("agent", "k"): torch.randn(8, 4, 16), "e": torch.randn(8, 4, 16)}, [8, 4])
        >>> out = loss(td)
        >>> sorted(out.keys())
        ['invariance', 'loss_barlow_twins', 'redundancy']
        >>> out["loss_barlow_twins"].shape
        torch.Size([])
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable tensordict keys.

        Attributes:
            projection (NestedKey): The trained view (``k_t`` in R2-Dreamer).
                Defaults to ``"projection"``.
            target (NestedKey): The target view (``e_t``), detached by default.
                Defaults to ``"target"``.
        """

        projection: NestedKey = "projection"
        target: NestedKey = "target"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys

    def __init__(
        self,
        *,
        redundancy_weight: float = 5e-4,
        eps: float = 1e-5,
        detach_target: bool = True,
    ):
        super().__init__()
        check_number("redundancy_weight", redundancy_weight, low=0)
        check_number("eps", eps, low=0, strict=True)
        self.register_buffer("redundancy_weight", torch.tensor(float(redundancy_weight)))
        self.eps = eps
        self.detach_target = detach_target

    @property
    def in_keys(self) -> list[NestedKey]:
        return [self.tensor_keys.projection, self.tensor_keys.target]

    @property
    def out_keys(self) -> list[NestedKey]:
        return ["loss_barlow_twins", "invariance", "redundancy"]

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Compute the loss from the two configured entries of ``tensordict``."""
        views = []
        for name in ("projection", "target"):
            key = getattr(self.tensor_keys, name)
            value = tensordict.get(key, None)
            if value is None:
                raise KeyError(
                    f"BarlowTwinsLoss: the {name} key {key!r} is missing from the input "
                    f"TensorDict (it has {sorted(map(str, tensordict.keys(True, True)))})."
                )
            if not isinstance(value, torch.Tensor):
                raise TypeError(
                    f"BarlowTwinsLoss: the {name} key {key!r} must hold a tensor [..., D]; "
                    f"got {type(value).__name__}."
                )
            views.append(value)
        invariance, redundancy = barlow_twins_terms(
            *views, eps=self.eps, detach_target=self.detach_target
        )
        loss = invariance + self.redundancy_weight * redundancy
        return TensorDict(
            loss_barlow_twins=loss,
            invariance=invariance.detach(),
            redundancy=redundancy.detach(),
        )
