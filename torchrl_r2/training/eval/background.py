"""Periodic evaluations in their own process, on a copy of the weights, so that training does not stop for them.

:class:`EvalProcess` starts one worker process (``spawn``: no forked OpenMP or
CUDA state) that builds the run's acting policy and its evaluation envs once,
then runs the evaluations it is sent, in order. Each job carries what makes an
evaluation the same as one run in the training process: a copy of the
networks' weights, torch's random state at the moment of the request, and the
frame count that stamps it. The worker keeps its env batch between jobs, as the
in-process :class:`~torchrl_r2.training.eval.Evaluator` keeps its own, so
a run's evaluation history is the same either way (on the same thread count).

The training process never waits for an evaluation except where a record must
be complete: before a checkpoint (so that it holds every evaluation requested
before it) and at the final evaluation, which runs in the training process.
"""

from __future__ import annotations

import multiprocessing as mp
import queue
import traceback
from dataclasses import dataclass

import torch
from torchrl.data import TensorSpec

from torchrl_r2.config import R2DreamerConfig
from torchrl_r2.envs.suites import Suite
from torchrl_r2.training.run_config import RunConfig

__all__ = ["EvalJob", "EvalProcess"]

#: Seconds :meth:`EvalProcess.close` waits for the worker before terminating it.
_JOIN_SECONDS = 30.0


@dataclass
class EvalJob:
    """One evaluation request.

    Attributes:
        frames (int): The env frame count that stamps the evaluation.
        weights (dict): ``nets.state_dict()`` on CPU, copied at the request.
        rng_state (torch.Tensor): ``torch.get_rng_state()`` at the request (the
            posterior latents are sampled during evaluation).
        cuda_rng_state (torch.Tensor or None): The CUDA generator's state too, on a
            CUDA learner.
        keep_frames (bool): Return env 0's frames for a video.
    """

    frames: int
    weights: dict
    rng_state: torch.Tensor
    keep_frames: bool
    cuda_rng_state: torch.Tensor | None = None


class EvalProcess:
    """Run evaluations in a worker process and hand back their results as they finish.

    Args:
        model (R2DreamerConfig): The run's learner settings (the worker builds the
            same networks).
        train (RunConfig): The run's settings: task, env seeds, episodes, device.
        observation_shape (tuple[int, ...]): ``make_agent``'s observation shape.
        action_spec (TensorSpec): The env's action spec.
        seed (int): Env ``i`` of the evaluation batch is seeded ``seed + i``.
        episode_steps (int): Agent steps of one episode.
        extras (dict[str, str]): The suite's extra flags (``Suite.extras``).
        suite (Suite, optional): The run's entry, registered in the worker when it has none
            of that name (a suite registered at run time). Defaults to ``None``.

    Examples:
        Starting the worker builds envs (needs dm_control), so this is a sketch::

            worker = EvalProcess(model, train, (3, 64, 64), env.action_spec, seed, 250, {})
            worker.submit(frames, agent.nets, keep_frames=False)
            for frames, result in worker.poll():  # later, without waiting
                ...
            worker.close()
    """

    def __init__(
        self,
        model: R2DreamerConfig,
        train: RunConfig,
        observation_shape: tuple[int, ...],
        action_spec: TensorSpec,
        seed: int,
        episode_steps: int,
        extras: dict[str, str],
        suite: Suite | None = None,
    ):
        context = mp.get_context("spawn")
        self._jobs = context.Queue()
        self._results = context.Queue()
        self._pending: list[int] = []
        self._process = context.Process(
            target=_worker,
            args=(
                model,
                train,
                observation_shape,
                action_spec,
                seed,
                episode_steps,
                dict(extras),
                self._jobs,
                self._results,
                suite,
            ),
            name="torchrl_r2-eval",
            daemon=True,
        )
        self._process.start()

    @property
    def pending(self) -> list[int]:
        """Frame stamps of the evaluations sent and not yet handed back, oldest first."""
        return list(self._pending)

    @property
    def pid(self) -> int | None:
        """The worker's process id."""
        return self._process.pid

    def submit(self, frames: int, nets: torch.nn.Module, *, keep_frames: bool = False) -> None:
        """Send an evaluation of ``nets``' current weights, stamped ``frames``; returns at once.

        Args:
            frames (int): The frame count of the evaluation.
            nets (torch.nn.Module): The networks whose weights the worker loads
                (copied to CPU now, so later updates do not reach the job).
            keep_frames (bool, optional): Return env 0's frames. Defaults to ``False``.
        """
        weights = {name: value.detach().to("cpu", copy=True) for name, value in nets.state_dict().items()}
        device = next(nets.parameters()).device
        cuda_state = torch.cuda.get_rng_state(device) if device.type == "cuda" else None
        self._jobs.put(EvalJob(frames, weights, torch.get_rng_state(), keep_frames, cuda_state))
        self._pending.append(frames)

    def poll(self, *, wait: bool = False) -> list[tuple[int, dict]]:
        """The finished evaluations, oldest first, as ``(frames, result)``.

        Args:
            wait (bool, optional): Block until every pending evaluation is back.
                Defaults to ``False`` (only what has finished).

        Returns:
            ``result`` is :func:`~torchrl_r2.training.eval.evaluate`'s dict.

        Raises:
            RuntimeError: the worker failed (its error is in the message) or exited.
        """
        finished = []
        while self._pending:
            try:
                frames, result = self._results.get(timeout=1.0) if wait else self._results.get_nowait()
            except queue.Empty:
                if not self._process.is_alive():
                    raise RuntimeError(
                        f"the evaluation process (pid {self.pid}) exited with code {self._process.exitcode} "
                        f"with evaluations at frames {self._pending} unfinished."
                    ) from None
                if wait:
                    continue
                break
            self._pending.remove(frames)
            if isinstance(result, str):  # the worker's traceback
                raise RuntimeError(f"the evaluation at frame {frames} failed in the evaluation process:\n{result}")
            finished.append((frames, result))
        return finished

    def close(self) -> None:
        """Stop the worker (pending evaluations are dropped)."""
        if self._process.is_alive():
            self._jobs.put(None)
            self._process.join(_JOIN_SECONDS)
            if self._process.is_alive():
                self._process.terminate()
                self._process.join()
        self._pending.clear()


def _worker(model, train, observation_shape, action_spec, seed, episode_steps, extras, jobs, results, suite) -> None:
    """The worker's loop: build the policy and the env batch once, then evaluate each job."""
    # torchrl (through torchrl_r2) is imported before any env library: the other order segfaults here.
    from torchrl_r2.agent import make_agent
    from torchrl_r2.envs import ensure_registered
    from torchrl_r2.training.collection import make_batched_env
    from torchrl_r2.training.eval.episodes import evaluate

    torch.set_num_threads(1)
    if suite is not None:
        ensure_registered(suite)
    agent = make_agent(model, observation_shape=observation_shape, action_spec=action_spec, device=train.device)
    env = None
    try:
        while (job := jobs.get()) is not None:
            try:
                if env is None:
                    env = make_batched_env(model, train, train.eval.episodes, seed)  # serial, as in-process evaluations
                agent.nets.load_state_dict(job.weights)
                torch.set_rng_state(job.rng_state)
                if job.cuda_rng_state is not None:
                    torch.cuda.set_rng_state(job.cuda_rng_state, train.device)
                result = evaluate(agent.policy, env, episode_steps, keep_frames=job.keep_frames, extras=extras)
            except Exception:  # handed to the training process, which raises it
                result = traceback.format_exc()
            results.put((job.frames, result))
    finally:
        if env is not None:
            env.close()
