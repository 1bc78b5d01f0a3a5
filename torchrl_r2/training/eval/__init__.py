"""Evaluation of a run: episodes, their statistics, the curve plot, videos, the Evaluator and its process.

One concept per module:

- :mod:`~torchrl_r2.training.eval.episodes`: run a policy for one episode per env
  (:func:`evaluate`, :func:`evaluate_random_policy`) and score a suite's flags;
- :mod:`~torchrl_r2.training.eval.random_policy`: :class:`UniformRandomPolicy`;
- :mod:`~torchrl_r2.training.eval.baseline`: the run's random baseline, in a process of its own while it trains
  (:class:`RandomBaselineProcess`, :func:`random_baseline_result`);
- :mod:`~torchrl_r2.training.eval.statistics`: :func:`return_statistics`, the test against random
  (:func:`verdict`) and :func:`final_return_line`;
- :mod:`~torchrl_r2.training.eval.curve`: :func:`save_curve`;
- :mod:`~torchrl_r2.training.eval.video`: :func:`save_video`;
- :mod:`~torchrl_r2.training.eval.evaluator`: the :class:`Evaluator` of a Trainer (schedule, records, summary);
- :mod:`~torchrl_r2.training.eval.background`: :class:`EvalProcess`, evaluations in a process of their own.
"""

from __future__ import annotations

from torchrl_r2.training.eval.background import EvalJob, EvalProcess
from torchrl_r2.training.eval.baseline import RandomBaselineProcess, random_baseline_result
from torchrl_r2.training.eval.curve import save_curve
from torchrl_r2.training.eval.episodes import (
    episode_extras,
    episode_success,
    evaluate,
    evaluate_random_policy,
    first_episode_mask,
)
from torchrl_r2.training.eval.evaluator import EVAL_SEED_OFFSET, TRAIN_EPISODES, Evaluator
from torchrl_r2.training.eval.random_policy import UniformRandomPolicy
from torchrl_r2.training.eval.statistics import THRESHOLD_STDERRS, final_return_line, return_statistics, verdict
from torchrl_r2.training.eval.video import save_video

__all__ = [
    "EVAL_SEED_OFFSET",
    "THRESHOLD_STDERRS",
    "TRAIN_EPISODES",
    "EvalJob",
    "EvalProcess",
    "Evaluator",
    "RandomBaselineProcess",
    "UniformRandomPolicy",
    "episode_extras",
    "episode_success",
    "evaluate",
    "evaluate_random_policy",
    "final_return_line",
    "first_episode_mask",
    "random_baseline_result",
    "return_statistics",
    "save_curve",
    "save_video",
    "verdict",
]
