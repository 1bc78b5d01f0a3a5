"""One entry point for every suite: :func:`make_env` looks the task up in :data:`~torchrl_r2.envs.SUITES`."""
from __future__ import annotations

import torch
from torchrl.envs import EnvBase

from torchrl_r2.envs.suites import EnvSettings, suite_of

__all__ = ["make_env"]


def make_env(
    task: str,
    *,
    seed: int = 0,
    from_pixels: bool = True,
    image_size: int = 64,
    action_repeat: int | None = None,
    device: torch.device | str = "cpu",
    time_limit: int | None = None,
    shadow_size: int | None = None,
) -> EnvBase:
    """Builds ``task`` with the suite that claims it (:func:`~torchrl_r2.envs.suite_of`, :meth:`~torchrl_r2.envs.Suite.make`).

    Every suite gives the same keys (``"pixels"`` uint8 ``(3, H, W)`` or
    ``"observation"``, ``"reward"``, ``"done"``/``"terminated"``/``"truncated"``,
    ``"is_init"``) plus its extras (Meta-World's ``"success"``). An env whose actions
    are indices (``Categorical``, ``MultiCategorical``) gets one-hot actions
    (:class:`~torchrl_r2.envs.OneHotActions`), the form the agent writes.

    Args:
        task (str): A task of one of :data:`~torchrl_r2.envs.SUITES`: a DMC
            ``"<domain>_<task>"`` name (``"walker_walk"``), a DMC-Subtle task
            (``"reacher_subtle"``), a Meta-World MT1 name (``"assembly-v3"``,
            ``"assembly"``), an Atari game (``"atari_pong"``), a Crafter task (``"crafter_reward"``),
            a Memory Maze task (``"memory_maze_9x9"``), ...
        seed, from_pixels, image_size, action_repeat, device, time_limit, shadow_size: The
            fields of :class:`~torchrl_r2.envs.EnvSettings`, with its defaults; ``None`` for
            ``action_repeat`` or ``time_limit`` keeps the suite entry's, for ``shadow_size``
            the task model's shadow map (DMC, DMC-Subtle and Meta-World take one).

    Returns:
        EnvBase: the env, batch size ``()``.

    Raises:
        ValueError: no suite claims ``task`` (the message lists every suite's tasks
            and the closest names), ``from_pixels=False`` for a suite without a
            state vector, or a ``shadow_size`` for a suite without a shadow map.

    Examples:
        >>> from torchrl_r2.envs import SUITES
        >>> env = make_env("cartpole_balance", from_pixels=False)  # "reach-v3" builds Meta-World
        >>> env.rollout(3)["observation"].shape, env.base_env.action_repeat == SUITES["dmc"].action_repeat
        (torch.Size([3, 5]), True)
    """
    settings = EnvSettings(
        from_pixels=from_pixels, image_size=image_size, action_repeat=action_repeat, time_limit=time_limit,
        seed=seed, device=device, shadow_size=shadow_size,
    )
    return suite_of(task).make(task, settings)
