"""Evaluation videos: frames written as a GIF."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["save_video"]


def save_video(frames: np.ndarray, path: str | Path, fps: int = 25) -> None:
    """Write ``[steps, H, W, C]`` uint8 frames as a GIF.

    Args:
        frames (np.ndarray): uint8 ``[steps, H, W, C]``, e.g. the ``"frames"`` of
            :func:`~torchrl_r2.training.eval.episodes.evaluate` with ``keep_frames=True``.
        path (str or Path): Output ``.gif``.
        fps (int, optional): Frames per second. Defaults to ``25``.

    Examples:
        >>> import tempfile
        >>> path = Path(tempfile.mkdtemp()) / "episode.gif"
        >>> save_video(np.zeros((3, 8, 8, 3), dtype=np.uint8), path)
        >>> path.is_file()
        True
    """
    import imageio.v2 as imageio

    imageio.mimsave(str(path), list(frames), duration=1000 / fps, loop=0)
