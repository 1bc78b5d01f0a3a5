"""Evaluation episodes (the mode action or uniform random actions), their statistics, curve plots and videos."""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from functools import partial
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.data import Binary, Bounded, Categorical, MultiCategorical, MultiOneHot, OneHot, TensorSpec
from torchrl.envs import EnvBase, SerialEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

__all__ = [
    "UniformRandomPolicy",
    "episode_extras",
    "episode_success",
    "evaluate",
    "evaluate_random_policy",
    "final_return_line",
    "first_episode_mask",
    "return_statistics",
    "save_curve",
    "save_video",
]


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
        rollout = env.rollout(
            max_steps, policy, break_when_any_done=False, break_when_all_done=True, auto_reset=True
        )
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


def return_statistics(returns: Sequence[float]) -> dict:
    """Mean, sample standard deviation and standard error of episode returns.

    The standard deviation is the sample one (``ddof=1``, Bessel's correction) and
    the standard error of the mean is ``std / sqrt(n)``. Neither is defined for a
    single episode: both are ``0.0`` then. Computed in float64.

    Args:
        returns (sequence of float): One return per episode, at least one.

    Returns:
        ``{"episodes": int, "return_mean": float, "return_std": float,
        "return_stderr": float, "returns": list[float]}``.

    Raises:
        ValueError: no returns.

    Examples:
        >>> stats = return_statistics([1.0, 2.0, 3.0, 6.0])
        >>> stats["episodes"], stats["return_mean"], round(stats["return_std"], 4), round(stats["return_stderr"], 4)
        (4, 3.0, 2.1602, 1.0801)
    """
    values = np.asarray(returns, dtype=np.float64)
    if values.size == 0:
        raise ValueError("return_statistics needs at least one episode return; got none.")
    std = float(values.std(ddof=1)) if values.size > 1 else 0.0
    return {
        "episodes": int(values.size),
        "return_mean": float(values.mean()),
        "return_std": std,
        "return_stderr": std / math.sqrt(values.size),
        "returns": [float(value) for value in values],
    }


def final_return_line(final: dict, random: dict | None = None) -> str:
    """The run's result in one line: ``final return A +- s (n) vs random B +- s (n)``.

    ``A`` and ``B`` are mean returns, ``s`` the sample standard deviations
    (``ddof=1``) and ``n`` the episodes, as :func:`return_statistics` gives them;
    the ``vs random`` part is left out without a random baseline.

    Args:
        final (dict): Statistics of the final evaluation (``"return_mean"``,
            ``"return_std"``, ``"episodes"``).
        random (dict, optional): The same for the uniform random policy.
            Defaults to ``None``.

    Examples:
        >>> final_return_line(return_statistics([200.0, 260.0]), return_statistics([100.0, 120.0, 80.0]))
        'final return 230.0 +- 42.4 (2) vs random 100.0 +- 20.0 (3)'
    """
    def part(stats: dict) -> str:
        return f"{stats['return_mean']:.1f} +- {stats['return_std']:.1f} ({stats['episodes']})"

    line = f"final return {part(final)}"
    return line if random is None else f"{line} vs random {part(random)}"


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


def evaluate_random_policy(
    make_env: Callable[[int], EnvBase],
    episodes: int,
    seed: int,
    max_steps: int,
    *,
    extras: Mapping[str, str] | None = None,
) -> dict:
    """One episode of the uniform random policy in each of ``episodes`` envs, env ``i`` seeded ``seed + i``.

    The actions come from a :class:`UniformRandomPolicy` seeded ``seed``, so the
    result depends only on the env factory and the two seeds.

    Args:
        make_env (Callable[[int], EnvBase]): Builds one env (batch size ``()``)
            from its seed.
        episodes (int): Envs, one episode each.
        seed (int): First env seed and the actions' seed.
        max_steps (int): Agent steps of one episode.
        extras (Mapping[str, str], optional): The suite's extra flags, as in
            :func:`evaluate`. Defaults to ``None``.

    Returns:
        The dict of :func:`evaluate` (``"frames"`` is ``None``).

    Examples:
        >>> from torchrl_r2.envs import make_env
        >>> make = lambda env_seed: make_env("cartpole_swingup", from_pixels=False, seed=env_seed, time_limit=20)
        >>> first, again = (evaluate_random_policy(make, 2, seed=5, max_steps=10) for _ in range(2))
        >>> len(first["returns"]), first["returns"] == again["returns"]
        (2, True)
    """
    env = SerialEnv(episodes, [partial(make_env, seed + i) for i in range(episodes)])
    try:
        return evaluate(UniformRandomPolicy(env.action_spec, seed), env, max_steps, extras=extras)
    finally:
        env.close()


def save_curve(
    history: list[dict],
    path: str | Path,
    title: str = "",
    *,
    random_baseline: float | None = None,
    train_episodes: list[dict] = (),
) -> None:
    """Write the eval-return curve (mean and per-episode spread) as a PNG.

    When every entry has a ``"success_rate"`` (Meta-World), it is drawn too, on a
    second y axis.

    Args:
        history (list[dict]): Entries ``{"frames": int, "returns": list[float]}``,
            optionally ``"success_rate": float``.
        path (str or Path): Output ``.png``.
        title (str, optional): Plot title.
        random_baseline (float, optional): The uniform random policy's mean return,
            drawn as a labelled horizontal line. Defaults to ``None`` (no line).
        train_episodes (list[dict], optional): Training episodes, ``{"frames": int,
            "return": float}`` each, drawn as points. Defaults to none.

    Examples:
        >>> import tempfile
        >>> from pathlib import Path
        >>> path = Path(tempfile.mkdtemp()) / "curve.png"
        >>> history = [{"frames": 0, "returns": [0.0, 1.0]}, {"frames": 100, "returns": [5.0, 9.0]}]
        >>> train = [{"frames": 40, "return": 2.0}, {"frames": 80, "return": 4.0}]
        >>> save_curve(history, path, "cartpole_swingup", random_baseline=3.5, train_episodes=train)
        >>> path.is_file()
        True
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    frames = np.array([h["frames"] for h in history])
    returns = [np.array(h["returns"]) for h in history]
    mean = np.array([r.mean() for r in returns])
    low = np.array([r.min() for r in returns])
    high = np.array([r.max() for r in returns])
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(frames, mean, marker="o", label="eval return (mean)")
    ax.fill_between(frames, low, high, alpha=0.25, label="min-max over episodes")
    if train_episodes:
        ax.scatter([e["frames"] for e in train_episodes], [e["return"] for e in train_episodes], s=12,
                   color="tab:gray", alpha=0.7, label="training episodes (sampled actions)")
    if random_baseline is not None:
        ax.axhline(random_baseline, color="tab:red", linestyle="--",
                   label=f"random policy (mean {random_baseline:.1f})")
    ax.set_xlabel("environment frames")
    ax.set_ylabel("episode return")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left")
    if all("success_rate" in h for h in history):
        rate_ax = ax.twinx()
        rate = [h["success_rate"] for h in history]
        rate_ax.plot(frames, rate, color="tab:green", marker="s", label="eval success rate")
        rate_ax.set_ylim(-0.05, 1.05)
        rate_ax.set_ylabel("success rate")
        rate_ax.legend(loc="lower right")
    fig.tight_layout()
    tmp = Path(path).with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    tmp.replace(path)


def save_video(frames: np.ndarray, path: str | Path, fps: int = 25) -> None:
    """Write ``[steps, H, W, C]`` uint8 frames as a GIF."""
    import imageio.v2 as imageio

    imageio.mimsave(str(path), list(frames), duration=1000 / fps, loop=0)
