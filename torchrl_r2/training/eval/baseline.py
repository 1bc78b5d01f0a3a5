"""The random baseline of a run, computed in a process of its own while the run trains.

The uniform random policy does not depend on what the agent learns, so
:class:`RandomBaselineProcess` starts it with the run, in one ``spawn``-started
worker at a low priority, and the run reads the result after its final evaluation.
On a 2-core machine it shares the collector's core (the collector renders a frame
per agent step and idles between them), so its 100 episodes cost the run no wall
time; :func:`random_baseline_result` is the same computation in this process.
The worker is handed the run's suite entry, so a suite that a script registered
at run time works there too; an entry that cannot be pickled (a lambda builder)
makes :meth:`RandomBaselineProcess.start` return ``None``, and the run computes
its baseline in its own process after the final evaluation.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import pickle
from collections.abc import Mapping
from concurrent.futures import Future, ProcessPoolExecutor
from functools import partial

import torch

from torchrl_r2.envs import Suite, ensure_registered, suite_of
from torchrl_r2.training.eval.episodes import evaluate_random_policy
from torchrl_r2.training.run_config import RunConfig
from torchrl_r2.training.run_env import make_task_env

__all__ = ["RandomBaselineProcess", "random_baseline_result"]


def random_baseline_result(train: RunConfig, seed: int, episode_steps: int, extras: Mapping[str, str]) -> dict:
    """The uniform random policy on ``train.eval.random_episodes`` envs, env ``i`` seeded ``seed + i``.

    The envs have the run's task, action repeat and episode length, and run
    ``train.eval.final_episodes`` at a time, so the first batch has the final
    evaluation's env seeds (:func:`~torchrl_r2.training.eval.evaluate_random_policy`).
    Where the suite has a state vector the policy steps the state env (no
    rendering): it ignores observations, and the state env gives the same rewards
    and done flags as the pixel env for the same seed and actions.

    Args:
        train (RunConfig): The run's settings.
        seed (int): The first env seed (the final evaluation's).
        episode_steps (int): Agent steps of one episode.
        extras (Mapping[str, str]): The suite's extra flags (``Suite.extras``).

    Returns:
        The dict of :func:`~torchrl_r2.training.eval.evaluate` over all episodes.

    Examples:
        >>> from torchrl_r2.training import RunConfig
        >>> train = RunConfig.from_overrides({"env.task": "cartpole_swingup", "env.time_limit": 20,
        ...                                   "eval.final_episodes": 2, "eval.random_episodes": 3})
        >>> len(random_baseline_result(train, seed=7, episode_steps=10, extras={})["returns"])
        3
    """
    state = "observation" in suite_of(train.env.task).observation_keys
    make = partial(make_task_env, train, from_pixels=False if state else None)
    return evaluate_random_policy(
        make, train.eval.random_episodes, seed, episode_steps, extras=extras, batch=train.eval.final_episodes
    )


def _in_worker(suite: Suite | None, train, seed: int, episode_steps: int, extras: dict) -> dict:
    if suite is not None:
        ensure_registered(suite)  # an entry registered at run time in the starting process
    return random_baseline_result(train, seed, episode_steps, extras)


def _quiet_worker() -> None:
    """The worker yields to the learner and the collector: low priority, one thread, one render thread."""
    os.nice(10)
    os.environ.setdefault("LP_NUM_THREADS", "1")  # Mesa's rasteriser threads, should the suite render
    torch.set_num_threads(1)


class RandomBaselineProcess:
    """:func:`random_baseline_result` in a worker process started now; :meth:`result` waits for it.

    Args:
        train (RunConfig): The run's settings.
        seed (int): The first env seed (the final evaluation's).
        episode_steps (int): Agent steps of one episode.
        extras (Mapping[str, str]): The suite's extra flags.
        suite (Suite, optional): The run's entry, registered in the worker when it has
            no entry of that name (one registered at run time). Defaults to ``None``
            (the worker's own registry).

    Examples:
        >>> from torchrl_r2.training import RunConfig
        >>> train = RunConfig.from_overrides({"env.task": "cartpole_swingup", "env.time_limit": 20,
        ...                                   "eval.final_episodes": 2, "eval.random_episodes": 3})
        >>> job = RandomBaselineProcess(train, seed=7, episode_steps=10, extras={})
        >>> job.result()["returns"] == random_baseline_result(train, 7, 10, {})["returns"]
        True
    """

    def __init__(
        self, train: RunConfig, seed: int, episode_steps: int, extras: Mapping[str, str], suite: Suite | None = None
    ):
        self._pool = ProcessPoolExecutor(1, mp_context=mp.get_context("spawn"), initializer=_quiet_worker)
        self._future: Future = self._pool.submit(_in_worker, suite, train, seed, episode_steps, dict(extras))

    @classmethod
    def start(cls, train: RunConfig, seed: int, episode_steps: int, suite: Suite) -> RandomBaselineProcess | None:
        """Start the worker for a run of ``suite``, or return ``None`` when the entry cannot be pickled.

        Args:
            train (RunConfig): The run's settings.
            seed (int): The first env seed (the final evaluation's).
            episode_steps (int): Agent steps of one episode.
            suite (Suite): The run's entry (``suite_of(train.env.task)``), handed to the worker.
        """
        try:
            pickle.dumps(suite)
        except (pickle.PicklingError, AttributeError, TypeError):
            return None
        return cls(train, seed, episode_steps, suite.extras, suite)

    def result(self) -> dict:
        """The baseline's result, once the worker has it; the worker then exits.

        Raises:
            RuntimeError: The worker failed (its exception is the cause) or died.
        """
        try:
            return self._future.result()
        except Exception as error:
            raise RuntimeError(f"the random baseline's worker process failed: {error!r}") from error
        finally:
            self.close()

    def close(self) -> None:
        """Stop the worker (a baseline still running is dropped)."""
        processes = list((self._pool._processes or {}).values())  # the executor forgets them at shutdown
        self._future.cancel()
        self._pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            if process.is_alive():
                process.terminate()
