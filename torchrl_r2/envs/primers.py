"""Recurrent-state primer for DreamerV3 acting policies.

The acting policy (``RSSMStateEstimatorV3`` + actor + a carry module) reads
``"state"``, ``"belief"`` and ``"previous_action"`` from the env's tensordict. No
DreamerV3 module implements ``make_tensordict_primer()``, so the env has to prime
these entries itself (TorchRL's collectors only add a primer for modules that
implement that method).
"""

from __future__ import annotations

import torch
from torchrl.data import Unbounded
from torchrl.envs import EnvBase, TensorDictPrimer, TransformedEnv

__all__ = ["add_state_primer"]


def add_state_primer(env: EnvBase, state_dim: int, belief_dim: int, action_dim: int) -> TransformedEnv:
    """Appends a :class:`~torchrl.envs.TensorDictPrimer` for the RSSM acting state.

    At every reset the primer writes zeros for ``"state"`` (z, flattened stochastic
    latent), ``"belief"`` (h, deterministic state) and ``"previous_action"``; during
    steps it carries the current values into ``"next"`` unless the policy wrote them.
    The specs are expanded to the env's batch size, so batched envs work too.

    Args:
        env (EnvBase): the env; a :class:`~torchrl.envs.TransformedEnv` gets the
            primer appended in place, any other env is wrapped.
        state_dim (int): size S of ``"state"`` (e.g. 32 * 16 = 512 for 12M).
        belief_dim (int): size H of ``"belief"`` (e.g. 2048 for 12M).
        action_dim (int): size A of ``"previous_action"``.

    Keys written (reset): ``"state"`` float32 ``(*B, S)``, ``"belief"`` float32
    ``(*B, H)``, ``"previous_action"`` float32 ``(*B, A)``, all zeros.

    Returns:
        TransformedEnv: the env with the primer as its last transform.

    Examples:
        >>> from torchrl_r2.envs import make_env
        >>> env = add_state_primer(make_env("cartpole_balance", from_pixels=False), 8, 4, 1)
        >>> td = env.reset()
        >>> print(td["state"].shape, td["belief"].shape, td["previous_action"].shape)
        torch.Size([8]) torch.Size([4]) torch.Size([1])
    """
    dims = {"state_dim": state_dim, "belief_dim": belief_dim, "action_dim": action_dim}
    for name, size in dims.items():
        if isinstance(size, bool) or not isinstance(size, int) or size < 1:
            raise ValueError(f"{name} must be a positive int; got {size!r}.")
    sizes = {"state": state_dim, "belief": belief_dim, "previous_action": action_dim}
    primer = TensorDictPrimer(
        {key: Unbounded(shape=(size,), dtype=torch.float32) for key, size in sizes.items()},
        default_value=0.0,
        expand_specs=True,
    )
    if not isinstance(env, TransformedEnv):
        env = TransformedEnv(env)
    return env.append_transform(primer)
