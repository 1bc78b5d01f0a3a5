"""Analysis of trained runs: occlusion saliency of the policy, the paper's learning curves, policy files.

:mod:`torchrl_r2.analysis.saliency`, :mod:`torchrl_r2.analysis.figures` and
:mod:`torchrl_r2.analysis.export` are also commands (``python -m
torchrl_r2.analysis.saliency --help``). This package does not import them, so
that ``python -m`` runs them without a double import; import what you need from
the submodules (:func:`~torchrl_r2.analysis.policy_file.load_policy` and
:func:`~torchrl_r2.analysis.policy_file.make_policy_env` are here too).
"""

from __future__ import annotations

from torchrl_r2.analysis.policy_file import load_policy, make_policy_env
from torchrl_r2.analysis.runs import find_run_dirs, load_agent, read_config, read_eval_history

__all__ = ["find_run_dirs", "load_agent", "load_policy", "make_policy_env", "read_config", "read_eval_history"]
