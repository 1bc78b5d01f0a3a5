"""The training loop: collect, replay, update, evaluate, log, checkpoint, resume.

TorchRL does the heavy lifting: a ``Collector`` steps the training envs with the
agent's recurrent policy (sampled actions), a ``TensorDictReplayBuffer`` with a
``SliceSampler`` serves sequences, ``DreamerV3UpdateRatio`` keeps the train ratio,
the learner is :class:`torchrl_r2.R2DreamerAgent` and the metrics go through
``torchrl.record.loggers``. Replay holds the authors' per-frame rows
(:class:`~torchrl_r2.training.frames.FrameStream`): every frame once, an episode's
first frame included, and slices that run across episode ends by default
(``train.slices``).
"""
from __future__ import annotations

import json
import logging
import math
import random
import time
from dataclasses import asdict
from functools import partial
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs import EnvBase, SerialEnv
from torchrl.envs.utils import ExplorationType
from torchrl.trainers.algorithms import DreamerV3UpdateRatio

from torchrl_r2.agent import make_agent
from torchrl_r2.config import R2DreamerConfig
from torchrl_r2.envs import FAULT_KEY, FaultTolerantEnv
from torchrl_r2.registry import get_method
from torchrl_r2.training.checkpoint import (
    load_checkpoint,
    resolve_checkpoint,
    rng_state,
    save_checkpoint,
    set_rng_state,
    write_text_atomic,
)
from torchrl_r2.training.config import TrainConfig, check_device
from torchrl_r2.training.envs import agent_shapes, make_run_env, make_task_env
from torchrl_r2.training.evaluation import (
    evaluate,
    evaluate_random_policy,
    final_return_line,
    return_statistics,
    save_curve,
    save_video,
)
from torchrl_r2.training.frames import TRAJ_KEY, FrameStream, learner_batch
from torchrl_r2.training.guard import NonFiniteGuard, NonFiniteUpdateError
from torchrl_r2.training.replay import make_replay_buffer, sample_rows, write_back
from torchrl_r2.transforms import RandomShift

__all__ = ["Trainer"]

log = logging.getLogger(__name__)

#: Evaluation env ``i`` is seeded ``seed + EVAL_SEED_OFFSET + i``, far from the training envs' seeds.
EVAL_SEED_OFFSET = 1_000_000


class Trainer:
    """Train an R2-Dreamer (or baseline) agent on a DMC or Meta-World task.

    Args:
        model (R2DreamerConfig): Learner hyperparameters.
        train (TrainConfig): Run settings. Both are validated before any env or
            network is built.

    Attributes:
        agent, buffer, run_dir, frames, updates, history: the learner, the replay
        buffer, the output directory, the env-frame and update counters and the
        evaluation history (``[{"frames", "episodes", "return_mean", "return_std",
        "return_stderr", "returns"}]``, plus ``"successes"`` and ``"success_rate"``
        on Meta-World; the final evaluation's entry has ``"final": True``).
        guard (NonFiniteGuard): Skips non-finite updates (``guard.skipped``
            counts them) and stops the run after ``max_nonfinite_skips`` in a row.
        env_faults (int): Training-env failures survived (each env runs in a
            :class:`~torchrl_r2.envs.FaultTolerantEnv`).

    Examples:
        Construction builds envs (needs dm_control), so this is a sketch::

            trainer = Trainer(R2DreamerConfig(size="tiny"), TrainConfig(task="cartpole_balance"))
            trainer.run()
    """

    def __init__(self, model: R2DreamerConfig, train: TrainConfig):
        model.validate()
        train.validate()
        check_device(train.device)
        method = get_method(model.rep_loss)
        if train.random_shift and method.augments_itself:
            raise ValueError(
                f"train.random_shift={train.random_shift} with model.rep_loss={model.rep_loss!r}: {method.title} "
                "already augments its own inputs; set train.random_shift=0."
            )
        if train.resume:
            resolve_checkpoint(train.resume)  # a bad path fails before any heavy work
        self.model_config, self.config = model, train
        if train.threads:
            torch.set_num_threads(train.threads)
        self.run_dir = Path(train.run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        _seed_everything(train.seed)

        probe = self._make_env(train.seed)
        self.action_dim, self.observation_shape = agent_shapes(probe, train.from_pixels)
        observation_key = "pixels" if train.from_pixels else "observation"
        probe.close()
        self.guard = NonFiniteGuard(train.max_nonfinite_skips)
        self.agent = make_agent(
            model,
            self.action_dim,
            self.observation_shape,
            device=train.device,
            compile_update=train.compile,
            mixed_precision=train.mixed_precision,
            guard=self.guard,
        )
        self.observation_key = observation_key
        # Collector transitions -> the authors' frame rows (one stream per training env).
        self.stream = FrameStream(train.num_envs, observation_key)
        # "R2-Dreamer + DA": the same random shift for all steps of a replayed sequence.
        self.augment = (
            RandomShift(train.random_shift, in_keys=[("next", observation_key)], same_across_time=True)
            if train.random_shift
            else None
        )
        self.buffer = make_replay_buffer(
            train.replay_capacity,
            train.batch_length + 1,  # a context row, then T steps
            slices=train.slices,
            memmap_dir=self.run_dir / "replay_memmap" if train.replay_memmap else None,
        )
        self.update_ratio = DreamerV3UpdateRatio(train.updates_per_step)
        self.frames = self.agent_steps = self.updates = self.episodes = self.env_faults = 0
        self.history: list[dict] = []
        # The frame count the newest checkpoint holds: the end of a run saves only what is new.
        self._saved: int | None = None
        self._warmed_up = False
        # Added to the collector's episode ids (which restart at 0 with every collector) to keep them
        # unique over the run; ``_episode_end`` is one past the largest id handed to replay.
        self.traj_offset = self._episode_end = 0
        self._next = {"eval": 0, "log": train.log_every, "checkpoint": train.checkpoint_every}
        self._learning = False
        self._eval_env: EnvBase | None = None
        self.logger = self._make_logger()
        if train.resume:
            self._resume(train.resume)
        (self.run_dir / "config.json").write_text(
            json.dumps({"model": asdict(model), "train": asdict(train)}, indent=2, default=str)
        )

    # ------------------------------------------------------------------ setup
    def _make_env(self, seed: int) -> EnvBase:
        return make_run_env(self.model_config, self.config, seed)

    def _make_batched_env(self, count: int, seed: int) -> EnvBase:
        # A failing env ends its episode as truncated and is rebuilt (torchrl_r2.envs.faults).
        if count == 1:
            return FaultTolerantEnv(partial(self._make_env, seed))
        return SerialEnv(count, [partial(FaultTolerantEnv, partial(self._make_env, seed + i)) for i in range(count)])

    def _make_logger(self):
        if self.config.logger == "none":
            return None
        from torchrl.record.loggers import get_logger

        kwargs = {}
        if self.config.logger == "wandb":
            kwargs["wandb_kwargs"] = {"mode": self.config.wandb_mode, "project": "torchrl-r2"}
        return get_logger(self.config.logger, str(self.run_dir), "logs", **kwargs)

    def _collector(self) -> Collector:
        config = self.config
        # After a resume the seeds move on, so new episodes differ from the first run's.
        seed = config.seed + self.frames
        return Collector(
            partial(self._make_batched_env, config.num_envs, seed),
            self.agent.policy,
            frames_per_batch=config.num_envs * config.steps_per_collect,
            total_frames=-1,
            exploration_type=ExplorationType.RANDOM,
            storing_device="cpu",
            env_device="cpu",
            policy_device=config.device,
        )

    # --------------------------------------------------------------- the loop
    def run(self) -> dict:
        """Train until ``config.frames``, evaluate, and return the summary that ``summary.json`` holds.

        The last collection is followed by the final evaluation (``final_episodes``
        fresh envs, in place of a periodic one) and, with ``random_baseline``, by
        the uniform random policy on the same env seeds; see :meth:`_finish`. A run
        resumed at or past ``config.frames`` trains no further.

        Returns:
            ``{"frames", "updates", "episodes", "final_eval_return", "wall_seconds",
            "final_eval"}``, plus ``"final_eval_success_rate"`` on Meta-World and
            ``"random_baseline"`` when it is on. ``"final_eval"`` and
            ``"random_baseline"`` are ``{"seed", "episodes", "return_mean",
            "return_std", "return_stderr", "returns"}`` (env ``i`` seeded
            ``seed + i``; sample std, ``ddof=1``; ``stderr = std / sqrt(episodes)``),
            plus ``"success_rate"`` on Meta-World.
        """
        from tqdm import tqdm

        config = self.config
        start, last = time.perf_counter(), {"time": time.perf_counter(), "frames": self.frames, "updates": self.updates}
        if self.frames >= config.frames:  # resumed at the end: only the final evaluation can be missing
            return self._finish(start)
        episode_return = torch.zeros(config.num_envs)
        metrics: TensorDictBase | None = None
        train_returns: list[float] = []
        progress = tqdm(
            total=config.frames, initial=self.frames, unit="frame", disable=not config.progress,
            dynamic_ncols=True, desc=config.task,
        )
        collector = self._collector()
        try:
            if self.frames >= self._next["eval"]:
                self._evaluate()
            for data in collector:
                # (N, t): N training envs, t agent steps each (a single env gives (t,))
                self.env_faults += int(data.get(("next", FAULT_KEY)).sum())
                data = data.select(*self.stream.input_keys())
                if data.ndim == 1:
                    data = data.unsqueeze(0)
                data.set(TRAJ_KEY, data.get(TRAJ_KEY) + self.traj_offset)
                self._episode_end = max(self._episode_end, int(data.get(TRAJ_KEY).max()) + 1)
                self.buffer.extend(self.stream(data))
                self.agent_steps += data.numel()
                self.frames = self.agent_steps * config.action_repeat
                train_returns += self._finished_episodes(data, episode_return)
                latest = self._train()
                metrics = latest if latest is not None else metrics
                progress.update(self.frames - progress.n)
                if self.frames >= config.frames:  # in place of a periodic one, before the last checkpoint
                    self._final_evaluation()
                elif self.frames >= self._next["eval"]:
                    self._evaluate()
                if self.frames >= self._next["log"]:
                    self._log(metrics, train_returns, last)
                    train_returns = []
                if self.frames >= self._next["checkpoint"]:
                    self._checkpoint()
                # tqdm itself shows frames, frames/s and the ETA.
                progress.set_postfix(
                    eval=f"{self.history[-1]['return_mean']:.1f}" if self.history else "-",
                    updates=self.updates,
                )
                if self.frames >= config.frames:
                    break
        finally:
            collector.shutdown()
            progress.close()
            if self._eval_env is not None:
                self._eval_env.close()
                self._eval_env = None
        return self._finish(start)

    def _finished_episodes(self, data: TensorDictBase, running: torch.Tensor) -> list[float]:
        # (N, t) cumulative rewards; only the (few) episode ends are visited in Python.
        cumulative = data.get(("next", "reward")).reshape(*data.batch_size).cumsum(1)
        done = data.get(("next", "done")).reshape(*data.batch_size)
        # (N,) cumulative reward at each env's last episode end in this batch
        consumed = torch.zeros_like(running)
        finished = []
        for env, step in done.nonzero().tolist():
            finished.append(float(running[env] + cumulative[env, step] - consumed[env]))
            running[env] = 0
            consumed[env] = cumulative[env, step]
        running += cumulative[:, -1] - consumed
        self.episodes += len(finished)
        return finished

    def _train(self) -> TensorDictBase | None:
        config = self.config
        if not self._learning:
            # Every env's stream must hold a full slice of T + 1 rows (the reference's start rule).
            if self.agent_steps // config.num_envs < config.batch_length + 1:
                return None
            self._learning = True
        metrics = None
        for _ in range(self.update_ratio(self.agent_steps)):
            rows, index = sample_rows(self.buffer, config.batch_size, config.batch_length + 1)
            batch = learner_batch(rows, self.observation_key, config.episode_starts)
            batch = batch.to(config.device, non_blocking=True)
            if self.augment is not None:
                batch = self.augment(batch)
            if self.config.compile and not self._warmed_up:
                # Compiles (and on CUDA captures) the update on a real batch, without training on it.
                self.agent.stepper.warmup(batch)
                self._warmed_up = True
            try:
                update_metrics = self.agent.update(batch)
            except NonFiniteUpdateError as error:
                raise NonFiniteUpdateError(
                    f"{error} The run stopped at frame {self.frames}; its checkpoints are untouched "
                    f"(resume with resume={str(self.run_dir)!r})."
                ) from error
            if self.guard.last_skipped:  # logged by the guard; nothing to write back
                continue
            metrics = update_metrics
            if config.latent_write_back:
                write_back(self.buffer, batch, index)
            self.updates += 1
        return metrics

    def _evaluate(self, *, final: bool = False) -> None:
        config = self.config
        if final:
            # Fresh envs: episode i starts from env seed eval_seed + i, as the random baseline's does.
            env = self._make_batched_env(config.final_episodes, self._eval_seed)
        else:
            if self._eval_env is None:
                self._eval_env = self._make_batched_env(config.eval_episodes, self._eval_seed)
            env = self._eval_env
        keep_frames = config.from_pixels and config.video_every and len(self.history) % config.video_every == 0
        try:
            result = evaluate(self.agent.policy, env, self._episode_steps, keep_frames=bool(keep_frames))
        finally:
            if final:
                env.close()
        entry = {"frames": self.frames, **return_statistics(result["returns"])}
        if result["success_rate"] is not None:  # Meta-World
            entry.update(successes=result["successes"], success_rate=result["success_rate"])
        if final:
            entry["final"] = True
        self.history.append(entry)
        self._next["eval"] = self.frames + config.eval_every
        with open(self.run_dir / "eval.jsonl", "a") as handle:
            handle.write(json.dumps(entry) + "\n")
        save_curve(self.history, self.run_dir / "curve.png", title=f"{config.task} ({self.model_config.rep_loss})")
        if result["frames"] is not None:
            (self.run_dir / "videos").mkdir(exist_ok=True)
            save_video(result["frames"], self.run_dir / "videos" / f"eval_{self.frames:010d}.gif")
        if self.logger is not None:
            self.logger.log_scalar("eval/return", result["return_mean"], step=self.frames)
            if "success_rate" in entry:
                self.logger.log_scalar("eval/success_rate", entry["success_rate"], step=self.frames)

    # ------------------------------------------------------- final evaluation
    @property
    def _eval_seed(self) -> int:
        return self.config.seed + EVAL_SEED_OFFSET

    @property
    def _episode_steps(self) -> int:
        return math.ceil(self.config.time_limit / self.config.action_repeat)

    def _final_evaluation(self) -> dict:
        """Evaluate on ``final_episodes`` fresh envs, unless the history already ends with it; return its entry."""
        last = self.history[-1] if self.history else None
        if last is not None and last["frames"] == self.frames:
            if last.get("final") and len(last["returns"]) == self.config.final_episodes:
                return last  # a finished run, resumed
            # An evaluation at this frame count from before a resume: the final one takes its place.
            self.history.pop()
            write_text_atomic(self.run_dir / "eval.jsonl", "".join(json.dumps(e) + "\n" for e in self.history))
        self._evaluate(final=True)
        return self.history[-1]

    def _random_baseline(self) -> dict:
        """The uniform random policy on the final evaluation's env seeds, task, action repeat and episode length.

        It ignores observations, so it steps the state-vector env (no rendering),
        which gives the same rewards and done flags as the pixel env for the same
        seed and actions (``tests/envs/test_pixels_state_equivalence.py``). The
        actions come from a generator seeded with the first env's seed.
        """
        make = partial(make_task_env, self.config, from_pixels=False)
        result = evaluate_random_policy(make, self.config.final_episodes, self._eval_seed, self._episode_steps)
        return self._statistics(result)

    def _statistics(self, result: dict) -> dict:
        # summary.json's "final_eval" / "random_baseline": env i was seeded seed + i.
        stats = {"seed": self._eval_seed, **return_statistics(result["returns"])}
        if result.get("success_rate") is not None:  # Meta-World
            stats["success_rate"] = result["success_rate"]
        return stats

    def _finish(self, start: float) -> dict:
        """Final evaluation, last checkpoint, random baseline, ``summary.json``, and the one-line report."""
        config = self.config
        final = self._statistics(self._final_evaluation())
        # A checkpoint at this frame count already holds the learner. The loop's last one holds the final
        # evaluation too; one added after a resume that trained nothing is not saved (replay was only loaded,
        # not written): a later resume re-runs it from the same weights, RNG state and env seeds, identically.
        if self._saved != self.frames:
            self._checkpoint()
        # Needs only the run's settings; its own generator leaves the global RNG alone.
        baseline = self._random_baseline() if config.random_baseline else None
        if baseline is not None:
            save_curve(self.history, self.run_dir / "curve.png", title=f"{config.task} ({self.model_config.rep_loss})",
                       random_baseline=baseline["return_mean"])
        summary = {
            "frames": self.frames,
            "updates": self.updates,
            "episodes": self.episodes,
            "final_eval_return": final["return_mean"],
            "wall_seconds": time.perf_counter() - start,
            "final_eval": final,
        }
        if "success_rate" in final:  # Meta-World
            summary["final_eval_success_rate"] = final["success_rate"]
        if baseline is not None:
            summary["random_baseline"] = baseline
        write_text_atomic(self.run_dir / "summary.json", json.dumps(summary, indent=2))
        line = final_return_line(final, baseline)
        print(line)
        log.info(line)
        if self.logger is not None:
            for group, stats in (("final_eval", final), ("random_baseline", baseline)):
                for name in ("return_mean", "return_std", "return_stderr", "success_rate"):
                    if stats is not None and name in stats:
                        self.logger.log_scalar(f"{group}/{name}", stats[name], step=self.frames)
        return summary

    def _log(self, metrics: TensorDictBase | None, train_returns: list[float], last: dict) -> None:
        now = time.perf_counter()
        elapsed = max(now - last["time"], 1e-9)
        scalars = {
            "fps": (self.frames - last["frames"]) / elapsed,
            "updates_per_second": (self.updates - last["updates"]) / elapsed,
            "updates": float(self.updates),
            "skipped_updates": float(self.guard.skipped),
            "env_faults": float(self.env_faults),
        }
        if train_returns:
            scalars["train/episode_return"] = float(np.mean(train_returns))
        if metrics is not None:
            # One host sync per log interval, not per update.
            scalars.update({f"train/{k}": float(v) for k, v in metrics.items() if v.numel() == 1})
        last.update(time=now, frames=self.frames, updates=self.updates)
        self._next["log"] = self.frames + self.config.log_every
        if self.logger is not None:
            for name, value in scalars.items():
                self.logger.log_scalar(name, value, step=self.frames)
        log.info("frames=%d %s", self.frames, json.dumps({k: round(v, 4) for k, v in scalars.items()}))

    # ------------------------------------------------------------ checkpoints
    def _checkpoint(self) -> None:
        # A non-finite state never replaces the last good checkpoint.
        NonFiniteGuard.check_module(self.agent.nets, "network")
        NonFiniteGuard.check_module(self.agent.loss_module, "learner")
        state = {
            "agent": self.agent.state_dict(),
            "update_ratio": self.update_ratio.state_dict(),
            "counters": {
                "frames": self.frames,
                "agent_steps": self.agent_steps,
                "updates": self.updates,
                "episodes": self.episodes,
                "learning": self._learning,
                "next": dict(self._next),
                "traj_offset": max(self.traj_offset, self._episode_end),
                "stream": self.stream.state_dict(),
                "env_faults": self.env_faults,
                "guard": self.guard.state_dict(),
            },
            "history": self.history,
            "rng": rng_state(),
            "logger": self.logger.state_dict() if self.logger is not None else None,
            "config": {"model": asdict(self.model_config), "train": asdict(self.config)},
        }
        save_checkpoint(self.run_dir, self.frames, state, self.buffer, keep=self.config.keep_checkpoints)
        self._saved = self.frames
        self._next["checkpoint"] = self.frames + self.config.checkpoint_every

    def _resume(self, path: str) -> None:
        state = load_checkpoint(path, self.buffer)
        self.agent.load_state_dict(state["agent"])
        self.update_ratio.load_state_dict(state["update_ratio"])
        counters = state["counters"]
        self.frames, self.agent_steps = counters["frames"], counters["agent_steps"]
        self.updates, self.episodes = counters["updates"], counters["episodes"]
        self._learning, self._next = counters["learning"], counters["next"]
        if "stream" not in counters:
            raise ValueError(
                f"resume={path!r}: this checkpoint holds transition replay from an older torchrl-r2 "
                "(before frame rows); start a new run."
            )
        self.traj_offset = self._episode_end = counters["traj_offset"]
        # The collector restarts every env: the stream closes their open episodes as truncated.
        self.stream.load_state_dict(counters["stream"])
        self.env_faults = counters["env_faults"]
        self.guard.load_state_dict(counters["guard"])
        self.history = state["history"]
        # Evaluations the killed process logged after this checkpoint are not part of the run.
        write_text_atomic(self.run_dir / "eval.jsonl", "".join(json.dumps(e) + "\n" for e in self.history))
        set_rng_state(state["rng"])
        self._saved = self.frames
        if self.logger is not None and state["logger"] is not None:
            self.logger.load_state_dict(state["logger"])
        log.info("resumed from %s at frame %d (%d updates)", path, self.frames, self.updates)


def _seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
