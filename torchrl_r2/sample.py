"""Synthetic replay batches with the learner's exact schema (tests, benchmarks, demos)."""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torchrl.data import TensorSpec

from torchrl_r2.config import R2DreamerConfig
from torchrl_r2.modules.action_space import ActionSpace

__all__ = ["make_sample"]


def make_sample(
    config: R2DreamerConfig,
    action_dim: int | None = None,
    *,
    action_spec: TensorSpec | None = None,
    batch: int = 16,
    length: int = 64,
    observation_shape: tuple[int, ...] = (3, 64, 64),
    device: torch.device | str = "cpu",
    generator: torch.Generator | None = None,
) -> TensorDict:
    """Return a random ``[batch, length]`` sample shaped like a replay slice.

    Entries: ``state`` ``[B, T, S*K]`` and ``belief`` ``[B, T, D]`` (zeros),
    ``action`` ``[B, T, A]`` (uniform in ``[-1, 1]``, or one-hots of uniform
    classes for discrete actions), ``is_init`` ``[B, T, 1]`` (true on the
    first step: each sequence starts an episode, its inputs zeroed), and under
    ``"next"``: the observation (``pixels`` uint8
    ``[B, T, C, H, W]`` or ``observation`` float ``[B, T, O]``), ``reward``
    ``[B, T, 1]`` float32, ``done`` / ``terminated`` / ``truncated`` ``[B, T, 1]``
    bool (all false).

    Args:
        config (R2DreamerConfig): Gives the latent sizes.
        action_dim (int, optional): Continuous action size ``A``.
        action_spec (TensorSpec, optional): The env's action spec, in place of
            ``action_dim``, as :func:`~torchrl_r2.make_agent` takes it.
        batch (int, optional): ``B``. Defaults to ``16``.
        length (int, optional): ``T``. Defaults to ``64``.
        observation_shape (tuple[int, ...], optional): ``(C, H, W)`` or ``(O,)``.
            Defaults to ``(3, 64, 64)``.
        device (torch.device or str, optional): Defaults to ``"cpu"``.
        generator (torch.Generator, optional): Source of randomness.

    Examples:
        >>> from torchrl_r2 import R2DreamerConfig, make_sample
        >>> sample = make_sample(R2DreamerConfig(size="tiny"), action_dim=2, batch=2, length=3)
        >>> sample.batch_size, sample["next", "pixels"].dtype
        (torch.Size([2, 3]), torch.uint8)
        >>> from torchrl.data import Categorical
        >>> one_hots = make_sample(R2DreamerConfig(size="tiny"), action_spec=Categorical(5), batch=2, length=3)
        >>> one_hots["action"].sum(-1)
        tensor([[1., 1., 1.],
                [1., 1., 1.]])
    """
    actions = ActionSpace.resolve(action_dim, action_spec)
    size = config.model
    shape = (batch, length)
    kwargs = {"device": device, "generator": generator}
    if len(observation_shape) == 3:
        observation = {"pixels": torch.randint(0, 256, (*shape, *observation_shape), dtype=torch.uint8, **kwargs)}
    else:
        observation = {"observation": torch.randn(*shape, *observation_shape, **kwargs)}
    flag = torch.zeros(*shape, 1, dtype=torch.bool, device=device)
    is_init = flag.clone()
    is_init[:, 0] = True
    return TensorDict(
        {
            "state": torch.zeros(*shape, size.stoch * size.classes, device=device),
            "belief": torch.zeros(*shape, size.deter, device=device),
            "action": actions.sample(shape, **kwargs),
            "is_init": is_init,
            "next": {
                **observation,
                "reward": torch.randn(*shape, 1, **kwargs),
                "done": flag.clone(),
                "terminated": flag.clone(),
                "truncated": flag.clone(),
            },
        },
        batch_size=shape,
        device=device,
    )
