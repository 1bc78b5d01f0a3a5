"""Deprecated alias of :mod:`torchrl_r2.training.run_env`, kept for one release: import from there.

The names below moved; this module goes in the next release.
"""
from __future__ import annotations

from torchrl_r2.training.run_env import (  # noqa: F401
    agent_shapes,
    make_run_env,
    make_task_env,
)

__all__ = ["agent_shapes", "make_run_env", "make_task_env"]
