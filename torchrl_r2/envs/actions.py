"""Index actions as one-hot actions: the form the discrete actor samples and the RSSM reads.

The one-hot actor (:class:`~torchrl_r2.modules.DreamerV3OneHotActor`) writes float
one-hot vectors, which the RSSM takes as its action input and replay stores. An env
whose action spec is ``Categorical`` (an index) or ``MultiCategorical`` (one index
per sub-action) is wrapped with :class:`OneHotActions` so that the policy never
converts anything: the env's spec becomes ``OneHot`` / ``MultiOneHot`` and the
transform turns each one-hot action back into the index on its way into the env.

Why ours: TorchRL 0.14.1 has no transform for this direction.
``DiscreteActionProjection`` maps one-hot actions to smaller one-hot actions and
``ActionDiscretizer`` maps continuous actions to discrete ones. The conversions
themselves are the specs' own (``Categorical.to_one_hot_spec``,
``OneHot.to_categorical``).
"""

from __future__ import annotations

import torch
from tensordict.utils import NestedKey
from torchrl.data import Binary, Categorical, Composite, TensorSpec
from torchrl.envs import EnvBase, TransformedEnv

from torchrl_r2._torchrl_compat import TransformHooks

__all__ = ["OneHotActions", "has_index_actions", "one_hot_actions"]


def has_index_actions(spec: TensorSpec) -> bool:
    """Whether ``spec`` is an index action spec: ``Categorical`` or ``MultiCategorical`` (not ``Binary``).

    Examples:
        >>> from torchrl.data import Categorical, OneHot
        >>> has_index_actions(Categorical(4)), has_index_actions(OneHot(4))
        (True, False)
    """
    return isinstance(spec, Categorical) and not isinstance(spec, Binary)


class OneHotActions(TransformHooks):
    """Give an env with ``Categorical`` / ``MultiCategorical`` actions a ``OneHot`` / ``MultiOneHot`` action spec.

    The action spec is replaced by the spec's one-hot counterpart
    (``Categorical.to_one_hot_spec``: the same number of classes, dtype bool). On
    each step, the one-hot action the policy wrote (float or bool) becomes the index
    the env expects (its argmax, per sub-action), in the env's own dtype; the
    caller's tensordict keeps the one-hot action.

    Args:
        action_key (NestedKey, optional): The action entry. Defaults to ``"action"``.

    Keys read (inverse, on step): ``action_key``, one-hot ``(..., n)`` (or the
    concatenated one-hots ``(..., sum(nvec))``). Keys written for the env:
    ``action_key``, the index ``(...)`` (or ``(..., len(nvec))``).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Categorical, Composite
        >>> transform = OneHotActions()
        >>> spec = transform.transform_action_spec(Composite(action=Categorical(4)))
        >>> type(spec["action"]).__name__, spec["action"].shape
        ('OneHot', torch.Size([4]))
        >>> transform.inv(TensorDict(action=torch.tensor([0.0, 0.0, 1.0, 0.0])))["action"]
        tensor(2)
    """

    def __init__(self, action_key: NestedKey = "action"):
        super().__init__(in_keys_inv=[action_key], out_keys_inv=[action_key])
        self._index_spec: Categorical | None = None
        self._one_hot_spec: TensorSpec | None = None

    def transform_action_spec(self, action_spec: TensorSpec) -> TensorSpec:
        key = self.in_keys_inv[0]
        spec = action_spec[key] if isinstance(action_spec, Composite) else action_spec
        if not has_index_actions(spec):
            raise TypeError(
                f"OneHotActions turns Categorical or MultiCategorical actions into one-hot ones; the "
                f"action spec at {key!r} is {type(spec).__name__}."
            )
        self._index_spec = spec
        self._one_hot_spec = spec.to_one_hot_spec()
        if isinstance(action_spec, Composite):
            action_spec = action_spec.clone()
            action_spec[key] = self._one_hot_spec
            return action_spec
        return self._one_hot_spec

    def _one_hot_and_index_specs(self) -> tuple[TensorSpec, Categorical]:
        if self._one_hot_spec is None:
            if self.parent is None:
                raise RuntimeError(
                    "OneHotActions reads the index spec from its env; append it to a TransformedEnv first."
                )
            self.transform_action_spec(self.parent.full_action_spec)
        return self._one_hot_spec, self._index_spec

    def invert(self, action: torch.Tensor) -> torch.Tensor:
        one_hot, index = self._one_hot_and_index_specs()
        return one_hot.to_categorical(action, safe=False).to(index.dtype)


def one_hot_actions(env: EnvBase) -> EnvBase:
    """``env`` itself when its actions are not indices, otherwise ``env`` with :class:`OneHotActions` appended.

    Args:
        env (EnvBase): Any TorchRL env; a :class:`~torchrl.envs.TransformedEnv` gets
            the transform appended in place, any other env is wrapped.

    Returns:
        EnvBase: an env whose action spec is not ``Categorical`` / ``MultiCategorical``.

    Examples:
        >>> from torchrl_r2.envs import make_env
        >>> env = make_env("cartpole_balance", from_pixels=False)
        >>> one_hot_actions(env) is env  # Bounded actions: nothing to do
        True
    """
    if not has_index_actions(env.action_spec):
        return env
    if not isinstance(env, TransformedEnv):
        env = TransformedEnv(env)
    return env.append_transform(OneHotActions())
