"""Environments."""
from __future__ import annotations

from torchrl_r2.envs.dmc import DMC_TASKS, make_dmc_env
from torchrl_r2.envs.faults import FAULT_KEY, FaultTolerantEnv
from torchrl_r2.envs.primers import add_state_primer

__all__ = ["DMC_TASKS", "FAULT_KEY", "FaultTolerantEnv", "add_state_primer", "make_dmc_env"]
