"""Deprecated alias of :mod:`torchrl_r2.training.eval`, kept for one release: import from there.

The names below moved; this module goes in the next release.
"""
from __future__ import annotations

from torchrl_r2.training.eval import (  # noqa: F401
    UniformRandomPolicy,
    episode_extras,
    episode_success,
    evaluate,
    evaluate_random_policy,
    final_return_line,
    first_episode_mask,
    return_statistics,
    save_curve,
    save_video,
)

__all__ = [
    "UniformRandomPolicy", "episode_extras", "episode_success", "evaluate", "evaluate_random_policy",
    "final_return_line", "first_episode_mask", "return_statistics", "save_curve", "save_video",
]
