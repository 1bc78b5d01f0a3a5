"""Environments."""
from __future__ import annotations

from torchrl_r2.envs.dmc import DMC_TASKS, make_dmc_env
from torchrl_r2.envs.factory import make_env
from torchrl_r2.envs.metaworld import METAWORLD_TASKS, make_metaworld_env
from torchrl_r2.envs.primers import add_state_primer

__all__ = ["DMC_TASKS", "METAWORLD_TASKS", "add_state_primer", "make_dmc_env", "make_env", "make_metaworld_env"]
