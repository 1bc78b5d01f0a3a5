"""Deprecated alias of :mod:`torchrl_r2.training.eval.background`, kept for one release: import from there.

The names below moved; this module goes in the next release.
"""
from __future__ import annotations

from torchrl_r2.training.eval.background import (  # noqa: F401
    EvalJob,
    EvalProcess,
)

__all__ = ["EvalJob", "EvalProcess"]
