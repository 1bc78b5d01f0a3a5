"""Deprecated alias of :mod:`torchrl_r2.training.eval.evaluator`, kept for one release: import from there.

The names below moved; this module goes in the next release.
"""
from __future__ import annotations

from torchrl_r2.training.eval.evaluator import (  # noqa: F401
    EVAL_SEED_OFFSET,
    TRAIN_EPISODES,
    Evaluator,
)

__all__ = ["EVAL_SEED_OFFSET", "TRAIN_EPISODES", "Evaluator"]
