"""Environments: DMC (with DMC-Subtle) and Meta-World MT1 as TorchRL envs, fault tolerance, the recurrent-state primer."""
from __future__ import annotations

from torchrl_r2.envs.dmc import DMC_TASKS, make_dmc_env
from torchrl_r2.envs.dmc_subtle import DMC_SUBTLE_TASKS, load_subtle_env
from torchrl_r2.envs.factory import make_env
from torchrl_r2.envs.faults import FAULT_KEY, FaultTolerantEnv
from torchrl_r2.envs.metaworld import METAWORLD_TASKS, make_metaworld_env
from torchrl_r2.envs.primers import add_state_primer

__all__ = [
    "DMC_SUBTLE_TASKS",
    "DMC_TASKS",
    "FAULT_KEY",
    "FaultTolerantEnv",
    "METAWORLD_TASKS",
    "add_state_primer",
    "load_subtle_env",
    "make_dmc_env",
    "make_env",
    "make_metaworld_env",
]
