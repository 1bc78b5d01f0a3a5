"""Environments: the suite table behind one ``make_env``, the shared action-repeat env, faults, the state primer.

:func:`make_env` builds a task of any suite from its settings (:class:`EnvSettings`, or a
suite's own subclass: :class:`DMCSettings`' camera, :class:`AtariSettings`' no-ops): there is
no builder per suite to call.

The suites are DMC, DMC-Subtle, Meta-World MT1, Atari 100k, Crafter and Memory Maze (:data:`SUITES`).
Each suite's module registers its own entry when it is imported; this package
imports them in the order of :data:`SUITES`.
"""

from __future__ import annotations

# isort: off
# Each suite's module registers its entry when imported; this order is the table's.
from torchrl_r2.envs.dmc import DMC_TASKS, DMCSettings
from torchrl_r2.envs.dmc_subtle import DMC_SUBTLE_TASKS, load_subtle_env
from torchrl_r2.envs.metaworld import METAWORLD_TASKS
from torchrl_r2.envs.atari import ATARI100K_TASKS, AtariSettings
from torchrl_r2.envs.crafter import CRAFTER_TASKS, crafter_score
from torchrl_r2.envs.memory_maze import MEMORY_MAZE_TASKS

# isort: on
from torchrl_r2.envs.actions import OneHotActions, one_hot_actions
from torchrl_r2.envs.base import ActionRepeatEnv, FrameStep
from torchrl_r2.envs.factory import make_env
from torchrl_r2.envs.faults import FAULT_KEY, FaultTolerantEnv
from torchrl_r2.envs.primers import add_state_primer
from torchrl_r2.envs.suites import (
    SUITES,
    EnvSettings,
    Suite,
    ensure_registered,
    register_suite,
    suite_of,
)

__all__ = [
    "ATARI100K_TASKS",
    "ActionRepeatEnv",
    "AtariSettings",
    "CRAFTER_TASKS",
    "DMC_SUBTLE_TASKS",
    "DMCSettings",
    "DMC_TASKS",
    "EnvSettings",
    "FAULT_KEY",
    "FaultTolerantEnv",
    "FrameStep",
    "METAWORLD_TASKS",
    "MEMORY_MAZE_TASKS",
    "OneHotActions",
    "SUITES",
    "Suite",
    "add_state_primer",
    "crafter_score",
    "ensure_registered",
    "load_subtle_env",
    "make_env",
    "one_hot_actions",
    "register_suite",
    "suite_of",
]
