"""The training loop: collect, frame rows into replay, update, then evaluate, log and checkpoint on schedule.

TorchRL does the heavy lifting: a ``Collector`` (or, with ``train.collection="async"``,
an ``AsyncCollector`` in a process of its own) steps the training envs with the
agent's recurrent policy (sampled actions; :mod:`~torchrl_r2.training.collection`
builds it for ``env.backend`` and rebuilds it when a worker process dies), a ``TensorDictReplayBuffer`` with a
``SliceSampler`` serves sequences, ``DreamerV3UpdateRatio`` keeps the train ratio,
the learner is :class:`torchrl_r2.R2DreamerAgent` and the metrics go through
``torchrl.record.loggers``. Replay holds the authors' per-frame rows
(:class:`~torchrl_r2.training.frames.FrameStream`): every frame once, an episode's
first frame included, and slices that run across episode ends by default
(``train.slices``). The counters and schedules are one
:class:`~torchrl_r2.training.progress.RunCounters`, the evaluations and the
summary an :class:`~torchrl_r2.training.eval.Evaluator`. Benchmarks and monitors subscribe to
the loop through :meth:`Trainer.add_callback` (:mod:`~torchrl_r2.training.callbacks`).
"""

from __future__ import annotations

import contextlib
import json
import logging
import random
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase
from torchrl.trainers.algorithms import DreamerV3UpdateRatio

from torchrl_r2.agent import make_agent
from torchrl_r2.config import R2DreamerConfig
from torchrl_r2.cpu_memory import retain_freed_memory
from torchrl_r2.envs import FAULT_KEY
from torchrl_r2.precision import resolve_mixed_precision
from torchrl_r2.training.autoresume import resolve_auto_resume
from torchrl_r2.training.callbacks import LoopCallbacks, LoopEvent
from torchrl_r2.training.checkpoint import resolve_checkpoint
from torchrl_r2.training.collection import TrainingCollection, make_batched_env
from torchrl_r2.training.eval import Evaluator, final_return_line
from torchrl_r2.training.frames import TRAJ_KEY, FrameStream, learner_batch
from torchrl_r2.training.guard import NonFiniteGuard, NonFiniteUpdateError
from torchrl_r2.training.loop_log import LogMark, finished_returns, loop_scalars
from torchrl_r2.training.progress import RunCounters, Schedules
from torchrl_r2.training.replay import make_replay_buffer, replay_device, sample_rows, write_back
from torchrl_r2.training.run_config import RunConfig, check_compatible, check_device, saved_config
from torchrl_r2.training.run_env import agent_shapes, make_run_env
from torchrl_r2.training.run_state import RunState
from torchrl_r2.transforms import RandomShift

__all__ = ["Trainer"]

log = logging.getLogger(__name__)


class Trainer:
    """Train an R2-Dreamer (or baseline) agent on a task of any suite (:data:`~torchrl_r2.envs.SUITES`).

    The env's action spec picks the actor (continuous or one-hot,
    :func:`~torchrl_r2.make_agent`).

    Args:
        model_config (R2DreamerConfig): Learner hyperparameters (``model_config``).
        config (RunConfig): Run settings (``config``). Both are validated before any
            env or network is built.

    Attributes:
        agent, buffer, run_dir: the learner, the replay buffer and the output directory.
        counters (RunCounters): Where the run stands: frames, agent steps, updates,
            episodes, env faults, the evaluate / log / checkpoint schedules, the
            frame stream and the guard. A checkpoint saves and restores it whole.
        frames, updates, env_faults (int): Read-only views of ``counters``;
            ``env_faults`` counts the training-env failures survived (each env runs
            in a :class:`~torchrl_r2.envs.FaultTolerantEnv`).
        guard (NonFiniteGuard): ``counters.guard``: skips non-finite updates
            (``guard.skipped`` counts them) and stops the run after
            ``max_nonfinite_skips`` in a row.
        evaluator (Evaluator): The evaluations and their records.
        run_state (RunState): What a checkpoint saves and a resume restores
            (:class:`~torchrl_r2.training.run_state.RunState`; ``run_state.save()`` writes one).
        callbacks (LoopCallbacks): The loop's callbacks (:meth:`add_callback`).
        collection (TrainingCollection or None): The training collector while
            :meth:`run` runs (``env.backend`` x ``train.collection``; it rebuilds the
            batched env when a worker process dies, see
            :mod:`torchrl_r2.training.collection`), ``None`` otherwise.
        history (list[dict]): ``evaluator.history``: ``[{"frames", "episodes",
            "return_mean", "return_std", "return_stderr", "returns"}]``, plus
            ``"successes"`` and ``"success_rate"`` on Meta-World (on Crafter the
            ``"unlocked_<name>"`` lists, ``"achievement_<name>_rate"`` and
            ``"crafter_score"``); the final evaluation's entry has ``"final": True``.

    Examples:
        Construction builds envs (needs dm_control), so this is a sketch::

            trainer = Trainer(R2DreamerConfig(size="tiny"), RunConfig(env=RunEnvSettings(task="cartpole_balance")))
            trainer.run()
    """

    def __init__(self, model_config: R2DreamerConfig, config: RunConfig):
        config = _checked(model_config, config)
        self.model_config, self.config = model_config, config
        _prepare_process(config)
        self.run_dir = Path(config.run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        with contextlib.closing(self._make_env(config.seed)) as probe:
            action_spec, observation_shape = agent_shapes(probe, config.env.from_pixels)
        self.observation_key = "pixels" if config.env.from_pixels else "observation"
        guard = NonFiniteGuard(config.train.max_nonfinite_skips)
        # train.mixed_precision="auto": bf16 only where the device computes it natively.
        self.precision = resolve_mixed_precision(config.train.mixed_precision, config.device)
        log.info("precision: %s (%s)", self.precision.dtype, self.precision.reason)
        self.agent = make_agent(
            model_config,
            observation_shape=observation_shape,
            action_spec=action_spec,
            device=config.device,
            compile_update=config.train.compile,
            mixed_precision=self.precision.mixed_precision,
            guard=guard,
        )
        # Collector transitions -> the authors' frame rows (one stream per training env).
        self.counters = RunCounters(
            Schedules.from_config(config), FrameStream(config.env.num_envs, self.observation_key), guard
        )
        self.augment = self._make_augment()
        self.buffer = self._make_buffer()
        # Host-to-device copies of sampled slices go through pinned memory (CPU replay, CUDA learner).
        self._pin = torch.device(config.device).type == "cuda" and self.buffer.storage.device.type == "cpu"
        self.update_ratio = DreamerV3UpdateRatio(config.train.updates_per_step)
        self._warmed_up = False
        self.collection: TrainingCollection | None = None
        self._episode_return = torch.zeros(config.env.num_envs)
        self.callbacks = LoopCallbacks()
        self.logger = self._make_logger()
        self.evaluator = self._make_evaluator(observation_shape, action_spec)
        self.run_state = RunState(
            self.agent,
            self.update_ratio,
            self.counters,
            self.evaluator,
            self.logger,
            self.buffer,
            self.run_dir,
            saved_config(model_config, config),
            config.checkpoint.keep,
        )
        if config.resume:
            self.run_state.restore(config.resume)
        (self.run_dir / "config.json").write_text(
            json.dumps({**saved_config(model_config, config), "resolved": self.resolved}, indent=2)
        )

    @property
    def resolved(self) -> dict:
        """What the run's ``"auto"`` settings became on this machine, and why (``config.json``, ``summary.json``).

        ``{"mixed_precision": {"setting", "mixed_precision", "native_bf16", "reason", "dtype"}}``
        (:class:`~torchrl_r2.precision.PrecisionChoice`).
        """
        return {"mixed_precision": self.precision.as_dict()}

    @property
    def frames(self) -> int:
        """Env frames so far (``counters.frames``)."""
        return self.counters.frames

    @property
    def updates(self) -> int:
        """Learner updates applied (``counters.updates``)."""
        return self.counters.updates

    @property
    def env_faults(self) -> int:
        """Training-env failures survived (``counters.env_faults``)."""
        return self.counters.env_faults

    @property
    def guard(self) -> NonFiniteGuard:
        """The non-finite guard of the learner's updates (``counters.guard``)."""
        return self.counters.guard

    @property
    def history(self) -> list[dict]:
        """The evaluation history (``evaluator.history``)."""
        return self.evaluator.history

    def add_callback(self, event: str, callback: Callable[[LoopEvent], None]) -> None:
        """Call ``callback(LoopEvent)`` after each ``event`` of :meth:`run` (:mod:`~torchrl_r2.training.callbacks`).

        Args:
            event (str): ``"collect"`` (a batch stored, before the learner trains on
                it), ``"update"`` (a learner update applied) or ``"evaluate"`` (an
                evaluation recorded), see :mod:`~torchrl_r2.training.callbacks`.
            callback (Callable[[LoopEvent], None]): Gets ``frames``, ``updates`` and
                the event's ``batch``, ``metrics`` or ``record``.

        Examples:
            A Trainer builds envs (needs dm_control), so this is a sketch::

                trainer.add_callback("collect", lambda info: print(info.frames, info.batch.shape))
        """
        self.callbacks.add(event, callback)

    # ------------------------------------------------------------------ setup
    def _make_augment(self) -> RandomShift | None:
        """ "R2-Dreamer + DA": the same random shift for all steps of a replayed sequence (``train.random_shift``)."""
        shift = self.config.train.random_shift
        return RandomShift(shift, in_keys=[("next", self.observation_key)], same_across_time=True) if shift else None

    def _make_buffer(self):
        train = self.config.train
        return make_replay_buffer(
            train.replay_capacity,
            train.batch_length + 1,  # a context row, then T steps
            slices=train.slices,
            memmap_dir=self.run_dir / "replay_memmap" if train.replay_memmap else None,
            device=replay_device(train.replay_device, self.config.device),
        )

    def _make_evaluator(self, observation_shape: tuple[int, ...], action_spec) -> Evaluator:
        config = self.config
        evaluator = Evaluator(
            self.agent.policy,
            self._make_batched_env,
            config,
            self.run_dir,
            self.counters.schedules.eval,
            title=f"{config.env.task} ({self.model_config.method.name})",
            logger=self.logger,
            on_record=self._evaluated,
        )
        if config.eval.background:
            evaluator.run_in_background(self.model_config, observation_shape, action_spec, self.agent.nets)
        return evaluator

    def _make_env(self, seed: int) -> EnvBase:
        return make_run_env(self.model_config, self.config, seed)

    def _make_batched_env(self, count: int, seed: int) -> EnvBase:
        # The evaluation envs: serial, each a FaultTolerantEnv (torchrl_r2.envs.faults).
        return make_batched_env(self.model_config, self.config, count, seed)

    def _make_logger(self):
        if self.config.logger.backend == "none":
            return None
        from torchrl.record.loggers import get_logger

        kwargs = {}
        if self.config.logger.backend == "wandb":
            kwargs["wandb_kwargs"] = {"mode": self.config.logger.wandb_mode, "project": "torchrl-r2"}
        return get_logger(self.config.logger.backend, str(self.run_dir), "logs", **kwargs)

    def make_collection(self) -> TrainingCollection:
        """The training collector (``env.backend`` x ``train.collection``), rebuilt when a worker process dies.

        :meth:`run` iterates one; a benchmark may iterate its own (with :meth:`store`) to time collection alone.
        """
        # After a resume the seeds move on, so new episodes differ from the first run's.
        return TrainingCollection(
            self.model_config,
            self.config,
            self.agent.policy,
            lambda: self.config.seed + self.counters.frames,
            on_restart=self._collector_restarted,
        )

    def _collector_restarted(self) -> None:
        """A worker process died and the collector is rebuilt: the fault counts, episode ids move on.

        The new envs start new episodes; the frame stream closes the open ones as truncated, as after a resume.
        """
        counters = self.counters
        counters.env_faults += 1
        counters.traj_offset = max(counters.traj_offset, counters.episode_end)
        self._episode_return.zero_()

    def _evaluated(self, record: dict) -> None:
        self.callbacks.emit("evaluate", frames=self.counters.frames, updates=self.counters.updates, record=record)

    def _at_end(self) -> bool:
        """Whether the run collected its ``config.train.steps`` frames."""
        return self.counters.frames >= self.config.train.steps

    # --------------------------------------------------------------- the loop
    def run(self) -> dict:
        """Train until ``config.train.steps`` frames, evaluate, and return the summary that ``summary.json`` holds.

        The last collection is followed by the final evaluation (``final_episodes``
        fresh envs, in place of a periodic one) and, with ``random_baseline``, by
        the uniform random policy on the same env seeds; see :meth:`_finish`. A run
        resumed at or past ``config.train.steps`` trains no further.

        Returns:
            ``{"frames", "updates", "episodes", "final_eval_return", "wall_seconds",
            "final_eval", "resolved"}`` (``"resolved"``: :attr:`resolved`), plus
            ``"final_eval_success_rate"`` on Meta-World
            (``"final_eval_crafter_score"`` and ``"final_eval_achievement_<name>_rate"``
            on Crafter) and ``"random_baseline"`` when it is on. ``"final_eval"`` and
            ``"random_baseline"`` are ``{"seed", "episodes", "return_mean",
            "return_std", "return_stderr", "returns"}`` (env ``i`` seeded
            ``seed + i``; sample std, ``ddof=1``; ``stderr = std / sqrt(episodes)``),
            plus ``"success_rate"`` on Meta-World (the rates and ``"crafter_score"`` on Crafter).
        """
        config, counters, schedules = self.config, self.counters, self.counters.schedules
        start = time.perf_counter()
        last = LogMark(start, counters.frames, counters.updates)
        if self._at_end():  # resumed at the end: only the final evaluation can be missing
            return self._finish(start)
        self._episode_return = episode_return = torch.zeros(config.env.num_envs)
        metrics: TensorDictBase | None = None
        train_returns: list[float] = []
        progress = self._progress_bar()
        collection = None
        if config.eval.random_baseline:  # it does not depend on the agent: computed while the run trains
            self.evaluator.start_random_baseline()
        try:
            collection = self.collection = self.make_collection()
            if schedules.eval.due(counters.frames):
                self.evaluator.evaluate(counters.frames)
            for data in collection:
                data = self.store(data)
                done = self._at_end()
                self.callbacks.emit("collect", frames=counters.frames, updates=counters.updates, batch=data)
                finished = finished_returns(data, episode_return)
                counters.episodes += len(finished)
                self.evaluator.record_training_episodes(counters.frames, finished)
                train_returns += finished
                latest = self._train()
                collection.updated(counters.updates)
                metrics = latest if latest is not None else metrics
                self.evaluator.collect()  # the background evaluations that finished (eval.background)
                progress.update(counters.frames - progress.n)
                if done:  # in place of a periodic one, before the last checkpoint
                    self.evaluator.final(counters.frames)
                elif schedules.eval.due(counters.frames):
                    self.evaluator.evaluate(counters.frames)
                if schedules.log.due(counters.frames):
                    last = self._log(metrics, train_returns, last, collection.wait_seconds)
                    train_returns = []
                if schedules.checkpoint.due(counters.frames):
                    self.run_state.save()
                # tqdm itself shows frames, frames/s and the ETA.
                progress.set_postfix(
                    eval=f"{self.history[-1]['return_mean']:.1f}" if self.history else "-",
                    updates=counters.updates,
                )
                if done:
                    break
        except BaseException:
            self.evaluator.cancel_random_baseline()
            raise
        finally:
            if collection is not None:
                collection.shutdown()
            self.collection = None
            progress.close()
            self.evaluator.close()
        return self._finish(start)

    def _progress_bar(self):
        """The run's tqdm bar over frames, from the frames done so far (off with ``progress=False``)."""
        from tqdm import tqdm

        config = self.config
        return tqdm(
            total=config.train.steps,
            initial=self.counters.frames,
            unit="frame",
            disable=not config.progress,
            dynamic_ncols=True,
            desc=config.env.task,
        )

    def store(self, data: TensorDictBase) -> TensorDictBase:
        """Count a collector batch and write its frame rows into replay; return it as ``(N, t)``.

        Args:
            data (TensorDictBase): A batch of :meth:`make_collection`, ``(N, t)`` (``(t,)`` for one env).
        """
        counters = self.counters
        # (N, t): N training envs, t agent steps each (a single env gives (t,))
        counters.env_faults += int(data.get(("next", FAULT_KEY)).sum())
        data = data.select(*counters.stream.input_keys())
        if data.ndim == 1:
            data = data.unsqueeze(0)
        data.set(TRAJ_KEY, data.get(TRAJ_KEY) + counters.traj_offset)
        counters.episode_end = max(counters.episode_end, int(data.get(TRAJ_KEY).max()) + 1)
        self.buffer.extend(counters.stream(data))
        counters.agent_steps += data.numel()
        counters.frames = counters.agent_steps * self.config.env.action_repeat
        return data

    def _train(self) -> TensorDictBase | None:
        config, counters = self.config, self.counters
        if not counters.learning:
            # Every env's stream must hold a full slice of T + 1 rows (the reference's start rule).
            if counters.agent_steps // config.env.num_envs < config.train.batch_length + 1:
                return None
            counters.learning = True
        metrics = None
        for _ in range(self.update_ratio(counters.agent_steps)):
            rows, index = sample_rows(self.buffer, config.train.batch_size, config.train.batch_length + 1)
            batch = learner_batch(rows, self.observation_key, config.train.episode_starts)
            if self._pin:
                batch = batch.pin_memory()
            batch = batch.to(config.device, non_blocking=True)
            if self.augment is not None:
                batch = self.augment(batch)
            if config.train.compile == "full" and not self._warmed_up:
                # Compiles (and on CUDA captures) the update on a real batch, without training on it.
                self.agent.stepper.warmup(batch)
                self._warmed_up = True
            try:
                update_metrics = self.agent.update(batch)
            except NonFiniteUpdateError as error:
                raise NonFiniteUpdateError(
                    f"{error} The run stopped at frame {counters.frames}; its checkpoints are untouched "
                    f"(resume with resume={str(self.run_dir)!r})."
                ) from error
            if self.guard.last_skipped:  # logged by the guard; nothing to write back
                continue
            metrics = update_metrics
            if config.train.latent_write_back:
                write_back(self.buffer, batch, index)
            counters.updates += 1
            self.callbacks.emit(
                "update", frames=counters.frames, updates=counters.updates, batch=batch, metrics=update_metrics
            )
        return metrics

    def _finish(self, start: float) -> dict:
        """Final evaluation, last checkpoint, random baseline, ``summary.json``, and the one-line report."""
        frames = self.counters.frames
        final = self.evaluator.final(frames)
        # A checkpoint at this frame count already holds the learner. The loop's last one holds the final
        # evaluation too; one added after a resume that trained nothing is not saved (replay was only loaded,
        # not written): a later resume re-runs it from the same weights, RNG state and env seeds, identically.
        if self.run_state.saved_frames != frames:
            self.run_state.save()
        baseline = self.evaluator.random_baseline() if self.config.eval.random_baseline else None
        summary = self.evaluator.summary(
            self.counters, final, baseline, time.perf_counter() - start, resolved=self.resolved
        )
        line = final_return_line(final, baseline)
        print(line)
        log.info(line)
        return summary

    def _log(
        self, metrics: TensorDictBase | None, train_returns: list[float], last: LogMark, wait_seconds: float
    ) -> LogMark:
        """Write one log line (rates since ``last``); return its mark, the next line's ``last``."""
        counters = self.counters
        now = LogMark(time.perf_counter(), counters.frames, counters.updates, wait_seconds)
        scalars = loop_scalars(counters, last, now, train_returns, metrics)
        counters.schedules.log.ran(counters.frames)
        if self.logger is not None:
            for name, value in scalars.items():
                self.logger.log_scalar(name, value, step=counters.frames)
        log.info("frames=%d %s", counters.frames, json.dumps({k: round(v, 4) for k, v in scalars.items()}))
        return now


def _checked(model_config: R2DreamerConfig, config: RunConfig) -> RunConfig:
    """Both configs checked, and compatible, before any heavy work; ``resume="auto"`` resolved."""
    model_config.validate()
    config.validate()
    check_device(config.device)
    check_compatible(model_config, config)
    config = resolve_auto_resume(config)  # resume="auto": this run directory's newest checkpoint, if any
    if config.resume:
        resolve_checkpoint(config.resume)  # a bad path fails here
    return config


def _prepare_process(config: RunConfig) -> None:
    """Threads, the heap's freed memory and every random generator, as the run asks."""
    if config.threads:
        torch.set_num_threads(config.threads)
    if config.train.retain_cpu_memory:
        retain_freed_memory()  # glibc keeps freed blocks: no page faults per large temporary
    random.seed(config.seed)
    np.random.seed(config.seed)
    torch.manual_seed(config.seed)
