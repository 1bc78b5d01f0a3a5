"""A run's evaluations: periodic ones, the final one, the random baseline, and the records they leave.

The :class:`Evaluator` runs the acting policy with its mode action
(:func:`~torchrl_r2.training.eval.evaluate`), in this process or, for the
periodic evaluations, in an :class:`~torchrl_r2.training.eval.EvalProcess`
(``eval.background``), and keeps the evaluation history. Each evaluation is
appended to ``eval.jsonl``, redraws ``curve.png``, may write a GIF and logs
``eval/return``. Periodic evaluations reuse one env
batch (``eval.episodes`` envs), which :meth:`Evaluator.close` closes. The final
evaluation runs on ``final_episodes`` fresh envs, and the random baseline on the
same env seeds. :meth:`Evaluator.summary` writes ``summary.json`` at the end of
a run.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path

import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.data import TensorSpec
from torchrl.envs import EnvBase

from torchrl_r2.config import R2DreamerConfig
from torchrl_r2.envs import suite_of
from torchrl_r2.training.checkpoint import write_text_atomic
from torchrl_r2.training.eval.background import EvalProcess
from torchrl_r2.training.eval.baseline import RandomBaselineProcess, random_baseline_result
from torchrl_r2.training.eval.curve import save_curve
from torchrl_r2.training.eval.episodes import evaluate
from torchrl_r2.training.eval.statistics import return_statistics, verdict
from torchrl_r2.training.eval.video import save_video
from torchrl_r2.training.progress import Every, RunCounters
from torchrl_r2.training.run_config import RunConfig

__all__ = ["EVAL_SEED_OFFSET", "TRAIN_EPISODES", "Evaluator"]

#: The training episodes' returns in a run directory, one ``{"frames", "return"}`` a line.
TRAIN_EPISODES = "train_episodes.jsonl"
#: Evaluation env ``i`` is seeded ``seed + EVAL_SEED_OFFSET + i``, far from the training envs' seeds.
EVAL_SEED_OFFSET = 1_000_000


class Evaluator:
    """Evaluate a run's policy and record the results in its directory and logger.

    Args:
        policy (TensorDictModuleBase): The recurrent acting policy.
        make_envs (Callable[[int, int], EnvBase]): ``(count, seed)`` -> a batch of
            ``count`` envs, env ``i`` seeded ``seed + i``, with the state primer.
        train (RunConfig): Task, episode length, episode counts, video interval.
        run_dir (Path): Where ``eval.jsonl``, ``curve.png``, ``videos/`` and
            ``summary.json`` go.
        schedule (Every): The evaluation schedule; every evaluation marks it as run.
        title (str): The curve's title.
        logger (torchrl.record.loggers.Logger, optional): Receives ``eval/return``
            (and ``eval/<flag>_rate`` for each of the suite's extras: Meta-World's
            ``eval/success_rate``; and ``eval/<name>`` for each of its metrics:
            Crafter's ``eval/crafter_score``), and the final statistics. Defaults to ``None``.
        on_record (Callable[[dict], None], optional): Called with each new history
            entry once it is written (the Trainer's ``"evaluate"`` callbacks,
            :mod:`~torchrl_r2.training.callbacks`). Defaults to ``None``.

    Attributes:
        background (EvalProcess or None): Where the periodic evaluations run after
            :meth:`run_in_background`; the final evaluation and the random baseline
            stay in this process.
        history (list[dict]): One entry per evaluation: ``{"frames", "episodes",
            "return_mean", "return_std", "return_stderr", "returns"}``, plus the
            suite's extras (:func:`~torchrl_r2.training.eval.episode_extras`:
            ``"successes"`` and ``"success_rate"`` on Meta-World), and the suite's
            metrics (``"crafter_score"`` on Crafter); the final evaluation's entry has
            ``"final": True``.
        suite (Suite): The suite of ``train.env.task`` (its extras, its observations).
        seed (int): Env ``i`` of every evaluation is seeded ``seed + i``
            (``train.seed + EVAL_SEED_OFFSET``).

    Examples:
        Evaluation builds envs (needs dm_control), so this is a sketch::

            evaluator = Evaluator(agent.policy, make_envs, train, run_dir, Every(train.eval.every, 0), "walker_walk")
            try:
                evaluator.evaluate(frames=0)
            finally:
                evaluator.close()
    """

    def __init__(
        self,
        policy: TensorDictModuleBase,
        make_envs: Callable[[int, int], EnvBase],
        train: RunConfig,
        run_dir: Path,
        schedule: Every,
        title: str,
        logger=None,
        on_record: Callable[[dict], None] | None = None,
    ):
        self.policy, self.make_envs, self.config = policy, make_envs, train
        self.background: EvalProcess | None = None
        self.nets: torch.nn.Module | None = None
        self.run_dir, self.schedule, self.title, self.logger = Path(run_dir), schedule, title, logger
        self.history: list[dict] = []
        self.train_episodes: list[dict] = []
        self.seed = train.seed + EVAL_SEED_OFFSET
        self.suite = suite_of(train.env.task)
        self._env: EnvBase | None = None
        self._baseline: RandomBaselineProcess | None = None
        self._on_record = on_record

    @property
    def env(self) -> EnvBase | None:
        """The periodic evaluations' env batch, built at the first one; ``None`` once closed."""
        return self._env

    @property
    def episode_steps(self) -> int:
        """Agent steps of one evaluation episode (the env's time limit over the action repeat)."""
        return math.ceil(self.config.env.time_limit / self.config.env.action_repeat)

    def close(self) -> None:
        """Close the periodic evaluations' envs (a later evaluation builds them again) and the evaluation process.

        Evaluations still running in the process are dropped.
        """
        if self.background is not None:
            self.background.close()
            self.background = None
        if self._env is not None:
            self._env.close()
            self._env = None

    def restore(self, history: list[dict], train_episodes: list[dict] = ()) -> None:
        """Take a checkpoint's history and training episodes; ``eval.jsonl`` and ``train_episodes.jsonl`` follow.

        Evaluations and episodes a killed process logged after that checkpoint are not part of the run.
        """
        self.history = history
        self.train_episodes = list(train_episodes)
        self._write_history()
        write_text_atomic(self.run_dir / TRAIN_EPISODES, "".join(json.dumps(e) + "\n" for e in self.train_episodes))

    def record_training_episodes(self, frames: int, returns: list[float]) -> None:
        """Keep the returns of the training episodes that ended by ``frames`` (sampled actions, exploration on).

        They are appended to ``train_episodes.jsonl`` (``{"frames", "return"}`` a line)
        and drawn on ``curve.png`` beside the evaluations.
        """
        if not returns:
            return
        entries = [{"frames": frames, "return": value} for value in returns]
        self.train_episodes += entries
        with open(self.run_dir / TRAIN_EPISODES, "a") as handle:
            handle.write("".join(json.dumps(e) + "\n" for e in entries))

    def evaluate(self, frames: int, *, final: bool = False) -> dict | None:
        """Evaluate at ``frames``: on the kept envs, or with ``final`` on ``final_episodes`` fresh ones.

        With an evaluation process (``background``), a periodic evaluation is only
        sent to it: its entry is recorded by a later :meth:`collect`.

        Returns:
            The new history entry (``None`` for an evaluation sent to the process).
        """
        config = self.config
        keep_frames = bool(
            config.env.from_pixels and config.eval.video_every and self._requested() % config.eval.video_every == 0
        )
        if self.background is not None and not final:
            self.background.submit(frames, self.nets, keep_frames=keep_frames)
            self.schedule.ran(frames)
            return None
        if final:
            # Fresh envs: episode i starts from env seed seed + i, as the random baseline's does.
            env = self.make_envs(config.eval.final_episodes, self.seed)
        else:
            if self._env is None:
                self._env = self.make_envs(config.eval.episodes, self.seed)
            env = self._env
        try:
            result = evaluate(self.policy, env, self.episode_steps, keep_frames=keep_frames, extras=self.suite.extras)
        finally:
            if final:
                env.close()
        self.schedule.ran(frames)
        return self._record(frames, result, final=final)

    def run_in_background(
        self,
        model: R2DreamerConfig,
        observation_shape: tuple[int, ...],
        action_spec: TensorSpec,
        nets: torch.nn.Module,
    ) -> None:
        """Send the periodic evaluations to an :class:`EvalProcess` from now on (``eval.background``).

        Args:
            model (R2DreamerConfig): The run's learner settings (the process builds
                the same networks).
            observation_shape (tuple[int, ...]): ``make_agent``'s observation shape.
            action_spec (TensorSpec): The env's action spec.
            nets (torch.nn.Module): The networks whose weights each evaluation copies.
        """
        self.nets = nets
        self.background = EvalProcess(
            model,
            self.config,
            observation_shape,
            action_spec,
            seed=self.seed,
            episode_steps=self.episode_steps,
            extras=self.suite.extras,
            suite=self.suite,
        )

    def collect(self, *, wait: bool = False) -> list[dict]:
        """Record the evaluations the evaluation process has finished (all pending ones with ``wait``).

        Without an evaluation process there is nothing to collect.

        Returns:
            The new history entries, oldest first.
        """
        if self.background is None:
            return []
        return [self._record(frames, result) for frames, result in self.background.poll(wait=wait)]

    def _requested(self) -> int:
        """Evaluations recorded or still running in the evaluation process."""
        return len(self.history) + (len(self.background.pending) if self.background is not None else 0)

    def _record(self, frames: int, result: dict, *, final: bool = False) -> dict:
        """Append an evaluation's entry to the history, ``eval.jsonl``, the curve, the videos and the logger."""
        entry = {"frames": frames, **return_statistics(result["returns"]), **self._extras(result)}
        if final:
            entry["final"] = True
        self.history.append(entry)
        with open(self.run_dir / "eval.jsonl", "a") as handle:
            handle.write(json.dumps(entry) + "\n")
        save_curve(self.history, self.run_dir / "curve.png", title=self.title, train_episodes=self.train_episodes)
        if result["frames"] is not None:
            (self.run_dir / "videos").mkdir(exist_ok=True)
            save_video(result["frames"], self.run_dir / "videos" / f"eval_{frames:010d}.gif")
        if self.logger is not None:
            self.logger.log_scalar("eval/return", result["return_mean"], step=frames)
            for name in self._rates(entry):
                self.logger.log_scalar(f"eval/{name}", entry[name], step=frames)
        if self._on_record is not None:
            self._on_record(entry)
        return entry

    def final(self, frames: int) -> dict:
        """The final evaluation at ``frames``: its statistics (``summary.json``'s ``"final_eval"``).

        It runs unless the history already ends with it (a finished run, resumed);
        a periodic evaluation at the same frame count (from before a resume) gives
        way to it.
        """
        self.collect(wait=True)
        last = self.history[-1] if self.history else None
        if last is not None and last["frames"] == frames:
            if last.get("final") and len(last["returns"]) == self.config.eval.final_episodes:
                return self._statistics(last)
            self.history.pop()
            self._write_history()
        return self._statistics(self.evaluate(frames, final=True))

    def start_random_baseline(self) -> None:
        """Start the random baseline in a process of its own (:class:`RandomBaselineProcess`).

        It does not depend on the agent, so it runs while the run trains;
        :meth:`random_baseline` then only waits for it.
        """
        if self._baseline is None:  # None again when the suite's entry cannot go to another process
            self._baseline = RandomBaselineProcess.start(self.config, self.seed, self.episode_steps, self.suite)

    def cancel_random_baseline(self) -> None:
        """Stop a random baseline started by :meth:`start_random_baseline` (the run failed)."""
        if self._baseline is not None:
            self._baseline.close()
            self._baseline = None

    def random_baseline(self) -> dict:
        """The uniform random policy's statistics (:func:`random_baseline_result`; ``summary.json``'s entry).

        ``eval.random_episodes`` envs with the final evaluation's task, action repeat
        and episode length, the first ``eval.final_episodes`` of them on its env seeds;
        on the state vector where the suite has one (no rendering). It is the result of
        :meth:`start_random_baseline`'s process when one was started, else computed here.
        """
        job, self._baseline = self._baseline, None
        if job is not None:
            result = job.result()
        else:
            result = random_baseline_result(self.config, self.seed, self.episode_steps, self.suite.extras)
        return self._statistics(result)

    def summary(
        self,
        counters: RunCounters,
        final: dict,
        baseline: dict | None,
        wall_seconds: float,
        *,
        resolved: dict | None = None,
    ) -> dict:
        """Write ``summary.json`` (and with a baseline, the curve with its line) and log the final statistics.

        Args:
            counters (RunCounters): Where the run stands.
            final (dict): The final evaluation's statistics.
            baseline (dict or None): The random policy's, when it ran.
            wall_seconds (float): The run's wall time.
            resolved (dict, optional): What the ``"auto"`` settings became (``Trainer.resolved``),
                stored as ``summary["resolved"]``.

        Returns:
            The summary; see :meth:`torchrl_r2.training.Trainer.run`.
        """
        if baseline is not None:
            save_curve(
                self.history,
                self.run_dir / "curve.png",
                title=self.title,
                random_baseline=baseline["return_mean"],
                train_episodes=self.train_episodes,
            )
        summary = {
            "frames": counters.frames,
            "updates": counters.updates,
            "episodes": counters.episodes,
            "final_eval_return": final["return_mean"],
            "wall_seconds": wall_seconds,
            "final_eval": final,
        }
        if resolved is not None:
            summary["resolved"] = resolved
        for name in self._rates(final):  # Meta-World: final_eval_success_rate; Crafter: final_eval_crafter_score
            summary[f"final_eval_{name}"] = final[name]
        if baseline is not None:
            summary["random_baseline"] = baseline
            summary["verdict"] = verdict(final, baseline)
        write_text_atomic(self.run_dir / "summary.json", json.dumps(summary, indent=2))
        if self.logger is not None:
            for group, stats in (("final_eval", final), ("random_baseline", baseline)):
                for name in ("return_mean", "return_std", "return_stderr", *self._rates(final)):
                    if stats is not None and name in stats:
                        self.logger.log_scalar(f"{group}/{name}", stats[name], step=counters.frames)
        return summary

    def _statistics(self, result: dict) -> dict:
        # summary.json's "final_eval" / "random_baseline": env i was seeded seed + i.
        stats = {"seed": self.seed, **return_statistics(result["returns"])}
        result = {**result, **self.suite.score(result)}
        stats.update({name: result[name] for name in self._rates(result)})
        return stats

    def _rates(self, result: dict) -> list[str]:
        """The ``<flag>_rate`` entries of the suite's extras, and its metrics, that ``result`` holds."""
        rates = [f"{flag}_rate" for flag in self.suite.extras if f"{flag}_rate" in result]
        return rates + [name for name in self.suite.metrics if name in result]

    def _extras(self, result: dict) -> dict:
        """The per-episode lists and rates of the suite's extras that ``result`` holds, and its metrics."""
        names = [name for name in self.suite.extras.values() if name in result]
        extras = {name: result[name] for name in [*names, *self._rates(result)]}
        return {**extras, **self.suite.score(extras)}

    def _write_history(self) -> None:
        write_text_atomic(self.run_dir / "eval.jsonl", "".join(json.dumps(e) + "\n" for e in self.history))
