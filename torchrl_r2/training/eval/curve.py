"""The learning-curve plot of a run: eval returns, their spread, training episodes and the random baseline."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["save_curve"]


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
        ax.scatter(
            [e["frames"] for e in train_episodes],
            [e["return"] for e in train_episodes],
            s=12,
            color="tab:gray",
            alpha=0.7,
            label="training episodes (sampled actions)",
        )
    if random_baseline is not None:
        ax.axhline(
            random_baseline, color="tab:red", linestyle="--", label=f"random policy (mean {random_baseline:.1f})"
        )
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
