"""Evaluation episodes with the mode action, learning-curve plots and videos."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

__all__ = ["episode_success", "evaluate", "first_episode_mask", "save_curve", "save_video"]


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
def evaluate(
    policy: TensorDictModuleBase, env: EnvBase, max_steps: int, *, keep_frames: bool = False
) -> dict:
    """Run one episode in each of the ``env.batch_size`` evaluation envs.

    The policy acts with its mode (``ExplorationType.DETERMINISTIC``). Rewards
    after an env's first ``done`` are ignored, so each env counts one episode.

    Args:
        policy (TensorDictModuleBase): The recurrent acting policy.
        env (EnvBase): A batched env (``SerialEnv`` / ``ParallelEnv``) with the
            state primer.
        max_steps (int): Agent steps of one episode.
        keep_frames (bool, optional): Return env 0's ``pixels`` frames
            ``[steps, H, W, C]`` uint8 for a video. Defaults to ``False``.

    Returns:
        ``{"returns": list[float], "return_mean": float, "frames": ndarray | None,
        "successes": list[bool] | None, "success_rate": float | None}``; the success
        entries are ``None`` unless the env writes ``"success"`` (Meta-World), see
        :func:`episode_success`.
    """
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = env.rollout(max_steps, policy, break_when_any_done=False, auto_reset=True)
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
    successes = None
    if ("next", "success") in rollout.keys(include_nested=True):
        successes = episode_success(rollout.get(("next", "success")).reshape(*rollout.batch_size), done)
    return {
        "returns": returns.tolist(),
        "return_mean": float(returns.mean()),
        "frames": frames,
        "successes": None if successes is None else successes.tolist(),
        "success_rate": None if successes is None else float(successes.float().mean()),
    }


def save_curve(history: list[dict], path: str | Path, title: str = "") -> None:
    """Write the eval-return curve (mean and per-episode spread) as a PNG.

    When every entry has a ``"success_rate"`` (Meta-World), it is drawn too, on a
    second y axis.

    Args:
        history (list[dict]): Entries ``{"frames": int, "returns": list[float]}``,
            optionally ``"success_rate": float``.
        path (str or Path): Output ``.png``.
        title (str, optional): Plot title.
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
