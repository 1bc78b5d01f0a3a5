"""Evaluation episodes with the mode action, learning-curve plots and videos."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

__all__ = ["evaluate", "save_curve", "save_video"]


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
        ``{"returns": list[float], "return_mean": float, "frames": ndarray | None}``.
    """
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = env.rollout(max_steps, policy, break_when_any_done=False, auto_reset=True)
    if rollout.ndim == 1:  # a single, unbatched env
        rollout = rollout.unsqueeze(0)
    # (N, steps)
    reward = rollout.get(("next", "reward")).reshape(*rollout.batch_size)
    done = rollout.get(("next", "done")).reshape(*rollout.batch_size)
    # Count a step until (and including) the env's first done.
    alive = torch.cat([torch.ones_like(done[:, :1]), ~done[:, :-1]], 1).long().cumprod(1).bool()
    returns = (reward * alive).sum(1)
    frames = None
    if keep_frames and "pixels" in rollout.keys():
        frames = rollout.get("pixels")[0][alive[0]].permute(0, 2, 3, 1).cpu().numpy()
    return {
        "returns": returns.tolist(),
        "return_mean": float(returns.mean()),
        "frames": frames,
    }


def save_curve(history: list[dict], path: str | Path, title: str = "") -> None:
    """Write the eval-return curve (mean and per-episode spread) as a PNG.

    Args:
        history (list[dict]): Entries ``{"frames": int, "returns": list[float]}``.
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
    ax.legend(loc="best")
    fig.tight_layout()
    tmp = Path(path).with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    tmp.replace(path)


def save_video(frames: np.ndarray, path: str | Path, fps: int = 25) -> None:
    """Write ``[steps, H, W, C]`` uint8 frames as a GIF."""
    import imageio.v2 as imageio

    imageio.mimsave(str(path), list(frames), duration=1000 / fps, loop=0)
