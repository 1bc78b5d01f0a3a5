"""One entry point for every suite: :func:`make_env` looks the task up in :data:`~torchrl_r2.envs.SUITES`."""

from __future__ import annotations

import dataclasses

from torchrl.envs import EnvBase

from torchrl_r2.envs.suites import EnvSettings, suite_of

__all__ = ["make_env"]


def make_env(task: str, settings: EnvSettings | None = None, **fields) -> EnvBase:
    """Builds ``task`` with the suite that claims it (:func:`~torchrl_r2.envs.suite_of`,
    :meth:`~torchrl_r2.envs.Suite.make`).

    The one entry point of every suite: there is no builder per suite to call. Every
    suite gives the same keys (``"pixels"`` uint8 ``(3, H, W)`` or ``"observation"``,
    ``"reward"``, ``"done"``/``"terminated"``/``"truncated"``, ``"is_init"``) plus its
    extras (Meta-World's ``"success"``, Crafter's achievements). An env whose actions
    are indices (``Categorical``, ``MultiCategorical``) gets one-hot actions
    (:class:`~torchrl_r2.envs.OneHotActions`), the form the agent writes.

    Args:
        task (str): A task of any suite: ``"walker_walk"`` (DMC), ``"reacher_subtle"``
            (DMC-Subtle), ``"assembly-v3"`` (Meta-World MT1), ``"atari_pong"``,
            ``"crafter_reward"``, ``"memory_maze_9x9"``.
        settings (EnvSettings, optional): The env's settings; ``fields`` change them.
        **fields: The fields of the suite's settings (:attr:`Suite.settings
            <torchrl_r2.envs.Suite.settings>`): those of every suite
            (:class:`~torchrl_r2.envs.EnvSettings`: ``from_pixels``, ``image_size``,
            ``action_repeat``, ``time_limit``, ``seed``, ``device``, ``shadow_size``) and
            the suite's own (DMC's ``camera_id``, Atari's ``noop_max``). ``None`` for
            ``action_repeat`` or ``time_limit`` keeps the suite entry's.

    Returns:
        EnvBase: the env, batch size ``()``.

    Raises:
        ValueError: no suite claims ``task`` (the message lists every suite's tasks
            and the closest names), ``from_pixels=False`` for a suite without a
            state vector, or a ``shadow_size`` for a suite without a shadow map.
        TypeError: a field the suite's settings lack (the message lists theirs).

    Examples:
        >>> from torchrl_r2.envs import SUITES
        >>> env = make_env("cartpole_balance", from_pixels=False)  # "reach-v3" builds Meta-World
        >>> env.rollout(3)["observation"].shape, env.base_env.action_repeat == SUITES["dmc"].action_repeat
        (torch.Size([3, 5]), True)
        >>> make_env("quadruped_walk", from_pixels=False, camera_id=0).base_env.camera_id
        0
    """
    suite = suite_of(task)
    if settings is None:
        settings = suite.settings_from(task, fields)
    elif fields:
        settings = dataclasses.replace(suite.resolved(settings), **fields)
    return suite.make(task, settings)
