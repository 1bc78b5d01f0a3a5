"""One entry point for every task family: DMC (``"walker_walk"``) or Meta-World (``"assembly-v3"``)."""
from __future__ import annotations

import torch
from torchrl.envs import TransformedEnv

from torchrl_r2.envs.dmc import make_dmc_env
from torchrl_r2.envs.metaworld import make_metaworld_env, metaworld_task_name

__all__ = ["is_metaworld_task", "make_env"]


def is_metaworld_task(task: str) -> bool:
    """Whether ``task`` names a Meta-World MT1 task (``"assembly-v3"`` or ``"assembly"``).

    DMC names are ``"<domain>_<task>"``; no MT1 name contains an underscore, so the
    two families never overlap.

    Args:
        task (str): a task name.

    Returns:
        bool: ``True`` for one of :data:`~torchrl_r2.envs.metaworld.METAWORLD_TASKS`.

    Examples:
        >>> is_metaworld_task("reach"), is_metaworld_task("reach-v3"), is_metaworld_task("reacher_easy")
        (True, True, False)
    """
    try:
        metaworld_task_name(task)
    except ValueError:
        return False
    return True


def make_env(
    task: str,
    *,
    from_pixels: bool = True,
    image_size: int = 64,
    action_repeat: int = 2,
    seed: int = 0,
    device: torch.device | str = "cpu",
    time_limit: int | None = None,
) -> TransformedEnv:
    """Builds ``task`` with :func:`make_metaworld_env` or :func:`make_dmc_env`, by its name.

    Both give the same keys (``"pixels"`` or ``"observation"``, ``"reward"``,
    ``"done"``/``"terminated"``/``"truncated"``, ``"is_init"``); Meta-World adds
    ``"success"``.

    Args:
        task (str): a Meta-World MT1 name (``"assembly-v3"``, ``"assembly"``) or a
            DMC ``"<domain>_<task>"`` name (``"walker_walk"``).
        from_pixels (bool, optional): pixels or the state vector. Defaults to ``True``.
        image_size (int, optional): square frame size. Defaults to ``64``.
        action_repeat (int, optional): simulator steps per agent step. Defaults to ``2``.
        seed (int, optional): task seed. Defaults to ``0``.
        device (torch.device or str, optional): output device. Defaults to ``"cpu"``.
        time_limit (int, optional): episode length in frames; ``None`` keeps the
            family's default (DMC 1000, Meta-World 500). Defaults to ``None``.

    Returns:
        TransformedEnv: the env, batch size ``()``.

    Raises:
        ValueError: ``task`` is neither: the Meta-World error (listing the MT1 tasks)
            for a name with a ``-``, the DMC error otherwise.

    Examples:
        >>> env = make_env("cartpole_balance", from_pixels=False)  # "reach-v3" builds Meta-World
        >>> print(env.rollout(3)["observation"].shape)
        torch.Size([3, 5])
    """
    # DMC names never contain "-": a near-miss such as "assembly-v2" gets Meta-World's error.
    maker = make_metaworld_env if is_metaworld_task(task) or "-" in task else make_dmc_env
    kwargs = {} if time_limit is None else {"time_limit": time_limit}
    return maker(
        task,
        from_pixels=from_pixels,
        image_size=image_size,
        action_repeat=action_repeat,
        seed=seed,
        device=device,
        **kwargs,
    )
