"""Evaluation episodes: run a policy (its mode action, or uniform random actions) for one episode per env.

Each env counts its first episode only (:func:`first_episode_mask`); a suite's extra
flags (Meta-World's ``success``) are scored per episode (:func:`episode_extras`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from functools import partial

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase, SerialEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_r2.training.eval.random_policy import UniformRandomPolicy

__all__ = ["episode_extras", "episode_success", "evaluate", "evaluate_random_policy", "first_episode_mask"]


def first_episode_mask(done: torch.Tensor) -> torch.Tensor:
    """Marks each env's steps up to and including its first ``done``.

    Args:
        done (torch.Tensor): bool ``(N, T)``, ``("next", "done")`` of a rollout.

    Returns:
        torch.Tensor: bool ``(N, T)``.

    Examples:
        >>> first_episode_mask(torch.tensor([[False, True, False], [False, False, False]]))
        tensor([[ True,  True, False],
                [ True,  True,  True]])
    """
    # (N, T): a step counts while no earlier step was done
    before = torch.cat([torch.ones_like(done[:, :1]), ~done[:, :-1]], 1)
    return before.long().cumprod(1).bool()


def episode_success(success: torch.Tensor, done: torch.Tensor) -> torch.Tensor:
    """Whether each env's first episode succeeded at any step (Meta-World's metric).

    Meta-World's per-step success is not latched (an object can leave the goal
    again), so an episode counts once ``success`` is set at any of its steps; the
    reference sums ``log_success`` over the episode and clips it at 1.

    Args:
        success (torch.Tensor): bool ``(N, T)``, ``("next", "success")`` of a rollout.
        done (torch.Tensor): bool ``(N, T)``, ``("next", "done")`` of the same rollout.

    Returns:
        torch.Tensor: bool ``(N,)``.

    Examples:
        >>> success = torch.tensor([[False, True, False], [False, False, True]])
        >>> done = torch.tensor([[False, False, True], [False, True, False]])
        >>> episode_success(success, done)  # env 1 succeeds only after its episode ended
        tensor([ True, False])
    """
    return (success & first_episode_mask(done)).any(1)


@torch.no_grad()
def _parameters(policy) -> list[torch.Tensor]:
    return list(policy.parameters()) if isinstance(policy, torch.nn.Module) else []


def episode_extras(rollout: TensorDictBase, done: torch.Tensor, extras: Mapping[str, str]) -> dict:
    """A suite's extra flags (the ``extras`` of its :class:`~torchrl_r2.envs.Suite`), per episode and as rates.

    For every ``flag -> name`` of ``extras`` whose ``("next", flag)`` the rollout
    holds, ``name`` is the per-env list of :func:`episode_success` (the flag set at
    any step of the env's first episode) and ``"<flag>_rate"`` the fraction of them.

    Args:
        rollout (TensorDictBase): ``(N, T)``.
        done (torch.Tensor): bool ``(N, T)``, ``("next", "done")`` of the rollout.
        extras (Mapping[str, str]): ``flag -> per-episode name``, e.g.
            ``{"success": "successes"}`` (Meta-World).

    Returns:
        dict: e.g. ``{"successes": [True, False], "success_rate": 0.5}``; empty when
        the rollout has none of the flags.

    Examples:
        >>> from tensordict import TensorDict
        >>> done = torch.tensor([[False, True], [False, True]])
        >>> rollout = TensorDict({("next", "success"): torch.tensor([[True, False], [False, False]])}, [2, 2])
        >>> episode_extras(rollout, done, {"success": "successes"})
        {'successes': [True, False], 'success_rate': 0.5}
    """
    entries = {}
    for flag, name in extras.items():
        if ("next", flag) in rollout.keys(include_nested=True):
            episodes = episode_success(rollout.get(("next", flag)).reshape(*rollout.batch_size), done)
            entries[name] = episodes.tolist()
            entries[f"{flag}_rate"] = float(episodes.float().mean())
    return entries


def evaluate(
    policy: TensorDictModuleBase,
    env: EnvBase,
    max_steps: int,
    *,
    keep_frames: bool = False,
    extras: Mapping[str, str] | None = None,
) -> dict:
    """Run one episode in each of the ``env.batch_size`` evaluation envs.

    The policy acts with its mode (``ExplorationType.DETERMINISTIC``), without an
    autograd graph (``torch.no_grad``). Rewards
    after an env's first ``done`` are ignored, so each env counts one episode, and
    the rollout stops once every env is done (TorchRL's ``break_when_all_done``).
    The rollout draws from a fork of torch's random state (the posterior latents
    are still sampled), so an evaluation leaves the caller's random stream as it
    was: a run's training does not depend on when, or how often, it evaluates.

    Args:
        policy (TensorDictModuleBase): The recurrent acting policy, or any callable
            that writes ``"action"`` (e.g. :class:`UniformRandomPolicy`).
        env (EnvBase): A batched env (``SerialEnv`` / ``ParallelEnv``), with the
            state primer for the recurrent policy.
        max_steps (int): Agent steps of one episode.
        keep_frames (bool, optional): Return env 0's ``pixels`` frames
            ``[steps, H, W, C]`` uint8 for a video. Defaults to ``False``.
        extras (Mapping[str, str], optional): The suite's extra flags
            (the ``extras`` of its :class:`~torchrl_r2.envs.Suite`), scored by :func:`episode_extras`.
            Defaults to ``None`` (none).

    Returns:
        ``{"returns": list[float], "return_mean": float, "frames": ndarray | None}``
        plus the entries of :func:`episode_extras` (Meta-World: ``"successes"``,
        ``"success_rate"``).
    """
    devices = sorted({p.device.index or 0 for p in _parameters(policy) if p.device.type == "cuda"})
    # No graph: the policy's parameters require grad, and a rollout that kept each step's graph would
    # hold every activation of every env and step (gigabytes for 10 envs x 1000 steps of the tiny model).
    with (
        torch.random.fork_rng(devices=devices),
        set_exploration_type(ExplorationType.DETERMINISTIC),
        torch.no_grad(),
    ):
        # The rollout ends once every env is done (an Atari episode is rarely its 27,000-step limit);
        # a done env is not stepped again and its later rows repeat its last one, masked out below.
        rollout = env.rollout(max_steps, policy, break_when_any_done=False, break_when_all_done=True, auto_reset=True)
    if rollout.ndim == 1:  # a single, unbatched env
        rollout = rollout.unsqueeze(0)
    # (N, steps)
    reward = rollout.get(("next", "reward")).reshape(*rollout.batch_size)
    done = rollout.get(("next", "done")).reshape(*rollout.batch_size)
    alive = first_episode_mask(done)
    returns = (reward * alive).sum(1)
    frames = None
    if keep_frames and "pixels" in rollout.keys():
        frames = rollout.get("pixels")[0][alive[0]].permute(0, 2, 3, 1).cpu().numpy()
    return {
        "returns": returns.tolist(),
        "return_mean": float(returns.mean()),
        "frames": frames,
        **episode_extras(rollout, done, extras or {}),
    }


def evaluate_random_policy(
    make_env: Callable[[int], EnvBase],
    episodes: int,
    seed: int,
    max_steps: int,
    *,
    extras: Mapping[str, str] | None = None,
    batch: int | None = None,
) -> dict:
    """One episode of the uniform random policy in each of ``episodes`` envs, env ``i`` seeded ``seed + i``.

    The envs run ``batch`` at a time: the batch that starts at env ``k`` takes its
    actions from a :class:`UniformRandomPolicy` seeded ``seed + k``. So the result
    depends only on the env factory, the two seeds and ``batch``, and the first
    ``batch`` episodes of a longer baseline are the shorter one's, action for action.

    Args:
        make_env (Callable[[int], EnvBase]): Builds one env (batch size ``()``)
            from its seed.
        episodes (int): Envs, one episode each.
        seed (int): First env seed and the first batch's actions' seed.
        max_steps (int): Agent steps of one episode.
        extras (Mapping[str, str], optional): The suite's extra flags, as in
            :func:`evaluate`. Defaults to ``None``.
        batch (int, optional): Envs stepped together. Defaults to ``None``: all of them.

    Returns:
        The dict of :func:`evaluate` over all ``episodes`` (``"frames"`` is ``None``).

    Examples:
        >>> from torchrl_r2.envs import make_env
        >>> make = lambda env_seed: make_env("cartpole_swingup", from_pixels=False, seed=env_seed, time_limit=20)
        >>> first, again = (evaluate_random_policy(make, 2, seed=5, max_steps=10) for _ in range(2))
        >>> len(first["returns"]), first["returns"] == again["returns"]
        (2, True)
        >>> longer = evaluate_random_policy(make, 5, seed=5, max_steps=10, batch=2)
        >>> len(longer["returns"]), longer["returns"][:2] == first["returns"]
        (5, True)
    """
    batch = episodes if batch is None else batch
    if batch < 1 or episodes < 1:
        raise ValueError(f"evaluate_random_policy needs episodes >= 1 and batch >= 1; got {episodes} and {batch}.")
    parts = []
    for start in range(0, episodes, batch):
        count = min(batch, episodes - start)
        env = SerialEnv(count, [partial(make_env, seed + start + i) for i in range(count)])
        try:
            parts.append(evaluate(UniformRandomPolicy(env.action_spec, seed + start), env, max_steps, extras=extras))
        finally:
            env.close()
    return _concatenated(parts, extras or {})


def _concatenated(parts: list[dict], extras: Mapping[str, str]) -> dict:
    """The results of :func:`evaluate` on consecutive env batches as one result."""
    if len(parts) == 1:
        return parts[0]
    returns = [value for part in parts for value in part["returns"]]
    merged = {"returns": returns, "return_mean": sum(returns) / len(returns), "frames": None}
    for flag, name in extras.items():
        if name in parts[0]:
            episodes = [value for part in parts for value in part[name]]
            merged[name] = episodes
            merged[f"{flag}_rate"] = sum(map(bool, episodes)) / len(episodes)
    return merged
