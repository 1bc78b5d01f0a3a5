"""The Trainer's final evaluation and random baseline: summary.json, eval.jsonl, the printed line, resumes."""

from __future__ import annotations

import contextlib
import io
import json
import logging
import math
import re
import shutil
import statistics

import pytest

pytest.importorskip("dm_control")
import torch  # noqa: E402
import torchrl  # noqa: E402,F401  (torchrl before dm_control)

from run_configs import train_config  # noqa: E402
from torchrl_r2 import R2DreamerConfig  # noqa: E402
from torchrl_r2.envs import make_env  # noqa: E402
from torchrl_r2.training import RunConfig, Trainer  # noqa: E402
from torchrl_r2.training import trainer as trainer_module  # noqa: E402
from torchrl_r2.training.eval import evaluator as evaluator_module  # noqa: E402

#: The last line: without a random baseline, and with one (a verdict, both means with their standard errors).
LINE = re.compile(r"final return -?\d+\.\d \+- \d+\.\d \(\d+\)")
VERDICT_LINE = re.compile(
    r"(learned|not above random yet): final return -?\d+\.\d \(se \d+\.\d, \d+ episodes\) vs random -?\d+\.\d "
    r"\(se \d+\.\d, \d+ episodes\), z -?(\d+\.\d|inf), (above|below) the threshold -?\d+\.\d \(random \+ 3 se\).*"
)
MODEL = dict(size="tiny", imagination_horizon=2, warmup_updates=0, lr=1e-3)
COMMON = dict(
    batch_size=2,
    batch_length=8,
    train_ratio=8,
    replay_capacity=1000,
    video_every=0,
    log_every=1000,
    threads=1,
    progress=False,
)


def _pixel_configs(run_dir, **train):
    # Pixel cartpole_swingup at action repeat 4 as the CPU demo, 15-step episodes, 3 collections of 40 frames.
    fields = dict(
        task="cartpole_swingup",
        image_size=32,
        action_repeat=4,
        time_limit=60,
        frames=120,
        num_envs=1,
        steps_per_collect=10,
        eval_every=1000,
        eval_episodes=1,
        final_episodes=3,
        random_baseline=True,
        random_episodes=7,
        checkpoint_every=1000,
        run_dir=str(run_dir),
        **COMMON,
    )
    fields.update(train)
    return R2DreamerConfig(**MODEL), train_config(**fields)


def _state_configs(run_dir, **train):
    # State cartpole_balance, periodic evaluations at 0, 40 and 80 frames; the run ends at 120.
    fields = dict(
        task="cartpole_balance",
        from_pixels=False,
        time_limit=60,
        frames=120,
        num_envs=2,
        steps_per_collect=5,
        eval_every=40,
        eval_episodes=1,
        final_episodes=2,
        checkpoint_every=40,
        keep_checkpoints=3,
        run_dir=str(run_dir),
        **COMMON,
    )
    fields.update(train)
    return R2DreamerConfig(**MODEL), train_config(**fields)


class _Records(logging.Handler):
    def __init__(self):
        super().__init__(logging.INFO)
        self.messages = []

    def emit(self, record):
        self.messages.append(record.getMessage())


def _run(trainer: Trainer) -> tuple[dict, str, list[str]]:
    """``trainer.run()``, with what it printed and what it logged through the Python logger."""
    logger, records = logging.getLogger(trainer_module.__name__), _Records()
    level = logger.level
    logger.addHandler(records)
    logger.setLevel(logging.INFO)
    try:
        with contextlib.redirect_stdout(io.StringIO()) as printed:
            summary = trainer.run()
    finally:
        logger.removeHandler(records)
        logger.setLevel(level)
    return summary, printed.getvalue(), records.messages


def _evaluations(run_dir) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "eval.jsonl").read_text().splitlines()]


def _expected_line(summary: dict) -> str:
    """The last line, or with a random baseline its start (the reason that follows is free text)."""
    final, random = summary["final_eval"], summary.get("random_baseline")
    if random is None:
        return f"final return {final['return_mean']:.1f} +- {final['return_std']:.1f} ({final['episodes']})"
    threshold = random["return_mean"] + 3 * random["return_stderr"]
    z = (final["return_mean"] - random["return_mean"]) / math.hypot(final["return_stderr"], random["return_stderr"])
    learned = final["return_mean"] > threshold
    return (
        f"{'learned' if learned else 'not above random yet'}: final return {final['return_mean']:.1f} "
        f"(se {final['return_stderr']:.1f}, {final['episodes']} episodes) vs random {random['return_mean']:.1f} "
        f"(se {random['return_stderr']:.1f}, {random['episodes']} episodes), z {z:.1f}, "
        f"{'above' if learned else 'below'} the threshold {threshold:.1f} (random + 3 se)"
    )


def _random_returns(config, seed: int, count: int) -> list[float]:
    """The uniform random policy's returns on ``count`` pixel envs seeded ``seed + i``, actions seeded ``seed``."""
    envs = [
        make_env(
            config.env.task,
            from_pixels=True,
            image_size=config.env.image_size,
            action_repeat=config.env.action_repeat,
            seed=seed + i,
            time_limit=config.env.time_limit,
        )
        for i in range(count)
    ]
    generator = torch.Generator().manual_seed(seed)
    returns, running = [0.0] * count, [True] * count
    states = [env.reset() for env in envs]
    for _ in range(math.ceil(config.env.time_limit / config.env.action_repeat)):
        # One uniform [-1, 1) action per env and step, drawn for the whole batch.
        actions = torch.rand(count, *envs[0].action_spec.shape, generator=generator) * 2 - 1
        for i, env in enumerate(envs):
            if running[i]:
                states[i]["action"] = actions[i]
                states[i] = env.step(states[i])
                returns[i] += states[i]["next", "reward"].item()
                running[i] = not states[i]["next", "done"].item()
                states[i] = env.step_mdp(states[i])
    for env in envs:
        env.close()
    assert not any(running)
    return returns


def _last_csv_value(run_dir, name: str) -> float:
    return float((run_dir / "logs" / "scalars" / f"{name}.csv").read_text().splitlines()[-1].split(",")[1])


@pytest.fixture(scope="module")
def pixel_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("pixels")
    curves = []
    save_curve = evaluator_module.save_curve
    with pytest.MonkeyPatch.context() as monkeypatch:
        monkeypatch.setattr(
            evaluator_module,
            "save_curve",
            lambda history, *args, **kwargs: (
                curves.append((list(history), kwargs)),
                save_curve(history, *args, **kwargs),
            ),
        )
        trainer = Trainer(*_pixel_configs(run_dir))
        summary, printed, logged = _run(trainer)
    return run_dir, trainer, summary, printed, logged, curves


@pytest.fixture(scope="module")
def state_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("state")
    trainer = Trainer(*_state_configs(run_dir))
    return (run_dir, trainer, *_run(trainer))


class TestFinalEvaluation:
    def test_summary_statistics_from_the_recorded_returns(self, pixel_run):
        run_dir, trainer, summary, *_ = pixel_run
        assert json.loads((run_dir / "summary.json").read_text()) == summary
        evals = _evaluations(run_dir)
        # The final evaluation is the run's last point, and no periodic one ran at its frame count.
        assert [e["frames"] for e in evals] == [0, 120] and summary["frames"] == 120
        assert evals[-1]["final"] and "final" not in evals[0]
        returns = evals[-1]["returns"]
        final = summary["final_eval"]
        assert final["returns"] == returns and final["episodes"] == len(returns) == 3
        assert final["return_mean"] == pytest.approx(math.fsum(returns) / 3, rel=1e-12)
        assert final["return_mean"] == summary["final_eval_return"]
        assert final["return_std"] == pytest.approx(statistics.stdev(returns), rel=1e-12)
        assert final["return_stderr"] == pytest.approx(statistics.stdev(returns) / math.sqrt(3), rel=1e-12)
        assert final["seed"] == trainer.config.seed + 1_000_000
        assert {"frames", "updates", "episodes", "wall_seconds"} <= summary.keys()

    def test_random_baseline_is_a_seeded_rollout_on_the_same_pixel_envs(self, pixel_run):
        _, trainer, summary, *_ = pixel_run
        config = trainer.config
        seed, batch, count = config.seed + 1_000_000, config.eval.final_episodes, config.eval.random_episodes
        assert (batch, count) == (3, 7)
        # Batches of the final evaluation's size: env seeds seed + i, each batch's actions seeded by its first env.
        returns = [
            value
            for start in range(0, count, batch)
            for value in _random_returns(config, seed + start, min(batch, count - start))
        ]
        random = summary["random_baseline"]
        assert random["returns"] == pytest.approx(returns, rel=1e-5)
        assert (random["episodes"], random["seed"]) == (count, summary["final_eval"]["seed"])
        assert random["return_mean"] == pytest.approx(statistics.fmean(random["returns"]), rel=1e-12)
        assert random["return_std"] == pytest.approx(statistics.stdev(random["returns"]), rel=1e-12)
        assert random["return_stderr"] == pytest.approx(random["return_std"] / math.sqrt(count), rel=1e-12)

    def test_one_line_printed_logged_and_scalars(self, pixel_run):
        run_dir, _, summary, printed, logged, _ = pixel_run
        (line,) = printed.splitlines()
        assert VERDICT_LINE.fullmatch(line) and line.startswith(_expected_line(summary))
        assert line in logged
        verdict = summary["verdict"]
        assert verdict["learned"] == line.startswith("learned:")
        assert verdict["threshold"] == pytest.approx(
            summary["random_baseline"]["return_mean"] + 3 * summary["random_baseline"]["return_stderr"], rel=1e-12
        )
        for group in ("final_eval", "random_baseline"):
            for name in ("return_mean", "return_std", "return_stderr"):
                assert _last_csv_value(run_dir, f"{group}/{name}") == pytest.approx(summary[group][name], rel=1e-6)

    def test_curve_ends_at_the_final_evaluation_with_the_random_mean(self, pixel_run):
        *_, summary, _, _, curves = pixel_run
        history, kwargs = curves[-1]
        assert history[-1]["final"] and history[-1]["returns"] == summary["final_eval"]["returns"]
        assert kwargs["random_baseline"] == summary["random_baseline"]["return_mean"]

    def test_resuming_a_finished_run_trains_no_further(self, pixel_run, tmp_path):
        run_dir, _, summary, printed, *_ = pixel_run
        copy = tmp_path / "run"
        shutil.copytree(run_dir, copy)
        evals = (copy / "eval.jsonl").read_text()
        checkpoints = sorted(p.name for p in (copy / "checkpoints").iterdir())
        again, printed_again, _ = _run(Trainer(*_pixel_configs(copy, resume=str(copy))))
        assert {k: v for k, v in again.items() if k != "wall_seconds"} == {
            k: v for k, v in summary.items() if k != "wall_seconds"
        }
        assert (copy / "eval.jsonl").read_text() == evals
        assert sorted(p.name for p in (copy / "checkpoints").iterdir()) == checkpoints
        assert json.loads((copy / "summary.json").read_text()) == again and printed_again == printed

    def test_a_run_that_ends_right_after_a_resume(self, pixel_run, tmp_path):
        run_dir, _, summary, *_ = pixel_run
        copy = tmp_path / "run"
        shutil.copytree(run_dir, copy)
        result, printed, _ = _run(Trainer(*_pixel_configs(copy, frames=160, resume=str(copy))))
        evals = _evaluations(copy)
        assert [e["frames"] for e in evals] == [0, 120, 160] and evals[-1]["final"]
        assert result["frames"] == 160 and result["updates"] > summary["updates"]
        assert result["final_eval"]["returns"] == evals[-1]["returns"]
        assert json.loads((copy / "summary.json").read_text()) == result
        # Same env seeds and generator: the baseline does not depend on what the agent learned.
        assert result["random_baseline"] == summary["random_baseline"]
        (line,) = printed.splitlines()
        assert line.startswith(_expected_line(result))


class TestFinalEvaluationOptions:
    def test_random_baseline_is_off_by_default(self, state_run):
        run_dir, _, summary, printed, logged = state_run
        assert (RunConfig().eval.random_baseline, RunConfig().eval.final_episodes) == (False, 10)
        assert "random_baseline" not in summary
        line = _expected_line(summary)
        assert LINE.fullmatch(line) and " vs random " not in line
        assert printed.splitlines() == [line] and line in logged
        assert not (run_dir / "logs" / "scalars" / "random_baseline").exists()

    def test_the_final_evaluation_takes_the_place_of_a_periodic_one(self, state_run):
        run_dir, _, summary, *_ = state_run
        evals = _evaluations(run_dir)
        assert [(e["frames"], e["episodes"], e.get("final", False)) for e in evals] == [
            (0, 1, False),
            (40, 1, False),
            (80, 1, False),
            (120, 2, True),
        ]
        assert summary["final_eval"]["returns"] == evals[-1]["returns"]
        for entry in evals:
            assert entry["return_std"] == (statistics.stdev(entry["returns"]) if entry["episodes"] > 1 else 0.0)

    def test_resumed_with_fewer_frames_the_final_evaluation_replaces_the_periodic_one(self, state_run, tmp_path):
        run_dir, *_ = state_run
        copy = tmp_path / "run"
        shutil.copytree(run_dir, copy)
        checkpoint = copy / "checkpoints" / "step_0000000080"
        result, _, _ = _run(Trainer(*_state_configs(copy, frames=80, resume=str(checkpoint))))
        evals = _evaluations(copy)
        assert [(e["frames"], e["episodes"], e.get("final", False)) for e in evals] == [
            (0, 1, False),
            (40, 1, False),
            (80, 2, True),
        ]
        assert result["frames"] == 80 and result["final_eval"]["returns"] == evals[-1]["returns"]
        # Nothing was trained, so no checkpoint is added; resumed again, the evaluation is re-run identically.
        assert sorted(p.name for p in (copy / "checkpoints").iterdir()) == sorted(
            p.name for p in (run_dir / "checkpoints").iterdir()
        )
        again, _, _ = _run(Trainer(*_state_configs(copy, frames=80, resume=str(checkpoint))))
        assert again["final_eval"] == result["final_eval"] and _evaluations(copy) == evals

    def test_the_eval_env_is_closed_when_training_fails(self, tmp_path, monkeypatch):
        trainer = Trainer(*_state_configs(tmp_path))
        seen = []

        def failing(self):
            seen.append(self.evaluator.env)
            raise RuntimeError("update failed")

        monkeypatch.setattr(Trainer, "_train", failing)
        with pytest.raises(RuntimeError, match="update failed"):
            trainer.run()
        assert seen[0] is not None and seen[0].is_closed and trainer.evaluator.env is None
        assert not (tmp_path / "summary.json").exists()
