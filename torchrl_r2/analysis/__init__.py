"""Analysis of trained runs: occlusion saliency of the policy and the paper's learning curves.

:mod:`torchrl_r2.analysis.saliency` and :mod:`torchrl_r2.analysis.figures` are
also commands (``python -m torchrl_r2.analysis.saliency --help``). This package
does not import them, so that ``python -m`` runs them without a double import;
import what you need from the submodules.
"""

from __future__ import annotations

from torchrl_r2.analysis.runs import find_run_dirs, load_agent, read_config, read_eval_history

__all__ = ["find_run_dirs", "load_agent", "read_config", "read_eval_history"]
