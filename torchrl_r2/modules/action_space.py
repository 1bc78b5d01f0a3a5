"""The agent's actions, read from an env's action spec: continuous in ``[-1, 1]``, or one-hot.

Every part of the learner that touches actions (the actor head, the RSSM's action
input, the imagination env's spec, synthetic samples, the replay check) asks one
:class:`ActionSpace` what the actions look like, so the kind is decided once, from
the TorchRL spec:

- ``Bounded`` (float): continuous, the agent writes float32 ``(A,)`` actions, about ``[-1, 1]``;
- ``OneHot`` or ``Categorical``: one-hot, float32 ``(n,)``;
- ``MultiOneHot`` or ``MultiCategorical``: one-hot, the sub-actions' float32
  one-hots side by side, ``(sum(nvec),)``.

An env with index actions (``Categorical``, ``MultiCategorical``) takes the one-hot
actions through :class:`~torchrl_r2.envs.OneHotActions` (which
:func:`~torchrl_r2.envs.make_env` adds).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import nn
from torchrl.data import (
    Binary,
    Bounded,
    Categorical,
    MultiCategorical,
    MultiOneHot,
    OneHot,
    TensorSpec,
)

__all__ = ["ACTION_KINDS", "ActionSpace"]

#: ``ActionSpace.kind`` values.
ACTION_KINDS = ("continuous", "one_hot")

_SUPPORTED = "Bounded (float, continuous), OneHot, Categorical, MultiOneHot or MultiCategorical"


@dataclass(frozen=True)
class ActionSpace:
    """What the agent's actions are: ``kind`` and the sizes that shape them.

    Args:
        kind (str): ``"continuous"`` (the bounded-normal actor) or ``"one_hot"``
            (the unimix one-hot actor).
        sizes (tuple of int): ``(A,)`` for continuous actions; the class count of
            each categorical sub-action for one-hot ones (``(n,)`` for a single one).

    Examples:
        >>> from torchrl.data import Bounded, Categorical, MultiOneHot
        >>> ActionSpace.from_spec(Bounded(-1.0, 1.0, shape=(6,)))
        ActionSpace(kind='continuous', sizes=(6,))
        >>> ActionSpace.from_spec(Categorical(4)).dim, ActionSpace.from_spec(MultiOneHot([2, 3])).sizes
        (4, (2, 3))
        >>> ActionSpace.from_spec(Categorical(4)).sample((2,), generator=torch.Generator().manual_seed(0))
        tensor([[1., 0., 0., 0.],
                [0., 0., 0., 1.]])
    """

    kind: str
    sizes: tuple[int, ...]

    def __post_init__(self) -> None:
        if self.kind not in ACTION_KINDS:
            raise ValueError(f"ActionSpace kind must be one of {ACTION_KINDS}; got {self.kind!r}.")
        sizes = self.sizes
        if (
            not sizes
            or any(isinstance(s, bool) or not isinstance(s, int) or s < 1 for s in sizes)
            or (self.kind == "continuous" and len(sizes) != 1)
        ):
            raise ValueError(f"ActionSpace sizes must be positive ints, one for continuous actions; got {sizes!r}.")

    @classmethod
    def continuous(cls, action_dim: int) -> ActionSpace:
        """``A`` continuous dimensions in ``[-1, 1]``."""
        if isinstance(action_dim, bool) or not isinstance(action_dim, int) or action_dim < 1:
            raise ValueError(f"action_dim must be a positive integer, got {action_dim!r}.")
        return cls("continuous", (action_dim,))

    @classmethod
    def from_spec(cls, spec: TensorSpec) -> ActionSpace:
        """The action space of one env's action spec (see the module docstring's table).

        Raises:
            TypeError: a spec of another class (``Unbounded``, ``Binary``, an integer
                ``Bounded``, a ``Composite``...); the message names it and the supported ones.
        """
        if isinstance(spec, MultiOneHot):
            return cls("one_hot", tuple(int(n) for n in spec.nvec))
        if isinstance(spec, OneHot):
            return cls("one_hot", (int(spec.n),))
        if isinstance(spec, MultiCategorical):
            # (k,) class counts (the first row of a batched spec's nvec)
            return cls("one_hot", tuple(int(n) for n in spec.nvec.reshape(-1, spec.nvec.shape[-1])[0]))
        if isinstance(spec, Categorical) and not isinstance(spec, Binary):
            return cls("one_hot", (int(spec.n),))
        if isinstance(spec, Bounded) and spec.dtype.is_floating_point and spec.ndim >= 1:
            return cls.continuous(int(spec.shape[-1]))
        raise TypeError(
            f"The action spec must be {_SUPPORTED}; got {type(spec).__name__} with dtype "
            f"{getattr(spec, 'dtype', None)} and shape {tuple(getattr(spec, 'shape', ()))}."
        )

    @classmethod
    def resolve(cls, action_dim: int | None = None, action_spec: TensorSpec | None = None) -> ActionSpace:
        """From exactly one of ``action_dim`` (continuous) or ``action_spec`` (any supported spec).

        Examples:
            >>> from torchrl.data import OneHot
            >>> ActionSpace.resolve(action_dim=2), ActionSpace.resolve(action_spec=OneHot(3)).kind
            (ActionSpace(kind='continuous', sizes=(2,)), 'one_hot')
        """
        if (action_dim is None) == (action_spec is None):
            raise ValueError(
                "Pass either action_dim (continuous actions in [-1, 1]) or action_spec (a TorchRL "
                f"{_SUPPORTED} spec), not {'both' if action_dim is not None else 'neither'}."
            )
        return cls.continuous(action_dim) if action_spec is None else cls.from_spec(action_spec)

    @property
    def dim(self) -> int:
        """Width ``A`` of an action vector (the RSSM's action input)."""
        return self.sizes[0] if self.kind == "continuous" else sum(self.sizes)

    @property
    def discrete(self) -> bool:
        """Whether the actions are one-hot."""
        return self.kind == "one_hot"

    def spec(self) -> TensorSpec:
        """The agent-side spec of one action: ``Bounded(-1, 1, (A,))`` or a float32 ``OneHot`` / ``MultiOneHot``."""
        if not self.discrete:
            return Bounded(-1.0, 1.0, shape=(self.dim,), dtype=torch.float32)
        if len(self.sizes) == 1:
            return OneHot(self.sizes[0], dtype=torch.float32)
        return MultiOneHot(list(self.sizes), dtype=torch.float32)

    def sample(
        self,
        shape: Sequence[int],
        *,
        device: torch.device | str | None = None,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """Uniform random actions ``(*shape, A)`` float32: ``U[-1, 1)`` entries, or one-hots of uniform classes."""
        shape = tuple(shape)
        if not self.discrete:
            return torch.rand(*shape, self.dim, device=device, generator=generator) * 2 - 1
        parts = [
            nn.functional.one_hot(torch.randint(size, shape, device=device, generator=generator), size)
            for size in self.sizes
        ]
        return torch.cat(parts, -1).float()
