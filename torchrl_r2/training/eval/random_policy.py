"""The uniform random policy of an env's action spec, with its own seeded generator (the random baseline)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.data import Binary, Bounded, Categorical, MultiCategorical, MultiOneHot, OneHot, TensorSpec

__all__ = ["UniformRandomPolicy"]


class UniformRandomPolicy:
    """Uniform random actions for an env's action spec, drawn from the policy's own seeded generator.

    The actions ignore the observations and leave torch's global random state alone,
    so one ``seed`` gives the same actions whatever else the process does. Each call
    draws one action for every env of the batch:

    - ``Bounded`` (continuous): ``low + (high - low) * u`` with ``u ~ U[0, 1)`` per
      entry, the numbers TorchRL's ``RandomPolicy(action_spec)`` draws after
      ``torch.manual_seed(seed)``;
    - ``OneHot`` / ``MultiOneHot``: a one-hot of a uniform class per sub-action;
    - ``Categorical`` / ``MultiCategorical``: a uniform index per sub-action.

    Args:
        action_spec (TensorSpec): The ``action_spec`` of a (batched) env, e.g.
            ``Bounded`` of shape ``(N, A)`` or ``OneHot`` of shape ``(N, n)``.
        seed (int): Seed of the generator.

    Keys written: ``"action"``, with the spec's shape and dtype.

    Raises:
        TypeError: ``action_spec`` is none of these (or an integer ``Bounded``).

    Examples:
        >>> from tensordict import TensorDict
        >>> from torchrl.data import OneHot
        >>> policy = UniformRandomPolicy(Bounded(-1.0, 1.0, shape=(2, 3)), seed=0)
        >>> action = policy(TensorDict())["action"]
        >>> action.shape, bool(action.abs().max() <= 1)
        (torch.Size([2, 3]), True)
        >>> UniformRandomPolicy(OneHot(4, shape=(2, 4)), seed=0)(TensorDict())["action"].sum(-1).tolist()
        [1, 1]
    """

    def __init__(self, action_spec: TensorSpec, seed: int):
        continuous = isinstance(action_spec, Bounded) and action_spec.dtype.is_floating_point
        discrete = isinstance(action_spec, (OneHot, Categorical)) and not isinstance(action_spec, Binary)
        if not (continuous or discrete):
            raise TypeError(
                "UniformRandomPolicy needs a continuous Bounded, OneHot, MultiOneHot, Categorical or "
                f"MultiCategorical action spec; got {type(action_spec).__name__} with dtype {action_spec.dtype}."
            )
        self.action_spec = action_spec
        self.generator = torch.Generator().manual_seed(seed)

    def _classes(self, sizes: Sequence[int], shape: Sequence[int]) -> list[torch.Tensor]:
        # One uniform class index per sub-action, each of shape ``shape``.
        return [torch.randint(size, tuple(shape), generator=self.generator) for size in sizes]

    def __call__(self, tensordict: TensorDictBase) -> TensorDictBase:
        spec = self.action_spec
        if isinstance(spec, OneHot):
            sizes = spec.nvec if isinstance(spec, MultiOneHot) else [spec.n]
            # (N, sum(sizes)): the sub-actions' one-hots side by side
            classes = self._classes(sizes, spec.shape[:-1])
            action = torch.cat([nn.functional.one_hot(c, size) for c, size in zip(classes, sizes)], -1)
        elif isinstance(spec, MultiCategorical):
            # (N, k): one index per sub-action
            nvec = spec.nvec.reshape(-1, spec.nvec.shape[-1])[0].tolist()
            action = torch.stack(self._classes(nvec, spec.shape[:-1]), -1)
        elif isinstance(spec, Categorical):
            action = self._classes([spec.n], spec.shape)[0]
        else:
            # (N, A) in [0, 1), then mapped onto [low, high)
            unit = torch.empty(spec.shape, dtype=spec.dtype).uniform_(generator=self.generator)
            action = spec.space.low + unit * (spec.space.high - spec.space.low)
        return tensordict.set("action", action.to(device=spec.device, dtype=spec.dtype))
