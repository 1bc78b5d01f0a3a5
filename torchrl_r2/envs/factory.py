"""One entry point for every suite: :func:`make_env` looks the task up in :data:`~torchrl_r2.envs.SUITES`."""
from __future__ import annotations

import torch
from torchrl.envs import EnvBase

from torchrl_r2.envs.actions import one_hot_actions
from torchrl_r2.envs.suites import suite_of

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
) -> EnvBase:
    """Builds ``task`` with the builder of the suite that claims it (:func:`~torchrl_r2.envs.suite_of`).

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
        seed (int, optional): Task seed. Defaults to ``0``.
        from_pixels (bool, optional): Pixels or the state vector (for suites that
            have one). Defaults to ``True``.
        image_size (int, optional): Square frame size. Defaults to ``64``.
        action_repeat (int, optional): Simulator frames per agent step; ``None``
            keeps the suite's (2 for DMC and Meta-World, 4 for Atari, 1 for Crafter and Memory Maze).
            Defaults to ``None``.
        device (torch.device or str, optional): Output device. Defaults to ``"cpu"``.
        time_limit (int, optional): Episode length in frames; ``None`` keeps the
            suite's (DMC 1000, Meta-World 500, Atari 108,000, Crafter 1000, Memory Maze 2000).
            Defaults to ``None``.

    Returns:
        EnvBase: the env, batch size ``()``.

    Raises:
        ValueError: no suite claims ``task`` (the message lists every suite's tasks
            and the closest names), or ``from_pixels=False`` for a suite without a
            state vector.

    Examples:
        >>> env = make_env("cartpole_balance", from_pixels=False)  # "reach-v3" builds Meta-World
        >>> print(env.rollout(3)["observation"].shape, env.base_env.action_repeat)
        torch.Size([3, 5]) 2
    """
    suite = suite_of(task)
    if not from_pixels and "observation" not in suite.observation_keys:
        raise ValueError(
            f"{suite.title} ({task!r}) has no state vector: its observations are {suite.observation_keys}; "
            "use from_pixels=True."
        )
    env = suite.make(
        task,
        from_pixels=from_pixels,
        image_size=image_size,
        action_repeat=suite.action_repeat if action_repeat is None else action_repeat,
        seed=seed,
        device=device,
        time_limit=suite.time_limit if time_limit is None else time_limit,
    )
    return one_hot_actions(env)
