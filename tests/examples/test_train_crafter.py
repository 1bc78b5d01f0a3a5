"""The Trainer on Crafter: discrete actions from pixels, achievement rates and the Crafter score per evaluation."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torchrl  # noqa: F401  (torchrl before the simulators)

pytest.importorskip("crafter")

from torchrl_r2 import R2DreamerConfig  # noqa: E402
from torchrl_r2.envs.crafter import ACHIEVEMENT_FLAGS, CRAFTER_ACHIEVEMENTS, evaluation_crafter_score  # noqa: E402
from torchrl_r2.modules import DreamerV3OneHotActor  # noqa: E402
from torchrl_r2.training import Trainer  # noqa: E402


def _evaluations(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "eval.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def crafter_run(tmp_path_factory, smoke_train_config):
    run_dir = tmp_path_factory.mktemp("crafter")
    model = R2DreamerConfig(size="tiny", encoder="torchrl", imagination_horizon=3, warmup_updates=0, lr=1e-3)
    train = smoke_train_config(
        "crafter_reward",
        run_dir,
        time_limit=40,
        frames=200,
        train_ratio=8,
        eval_every=100,
        final_episodes=2,
        random_baseline=True,
        random_episodes=2,
        log_every=100,
        checkpoint_every=1000,
    )
    trainer = Trainer(model, train)
    return run_dir, trainer, trainer.run()


class TestCrafterRun:
    def test_runs_with_the_one_hot_actor(self, crafter_run):
        _, trainer, summary = crafter_run
        assert isinstance(trainer.agent.nets.actor, DreamerV3OneHotActor)
        assert trainer.agent.nets.action_space.sizes == (17,)
        assert summary["frames"] >= 200 and summary["updates"] > 0

    def test_every_evaluation_has_the_achievements_and_the_score(self, crafter_run):
        run_dir, _, _ = crafter_run
        evals = _evaluations(run_dir)
        assert [e["frames"] for e in evals] == [0, 100, 200]
        for entry in evals:
            episodes = len(entry["returns"])
            for flag, name in zip(ACHIEVEMENT_FLAGS, CRAFTER_ACHIEVEMENTS):
                unlocked = entry[f"unlocked_{name}"]
                assert len(unlocked) == episodes and all(isinstance(u, bool) for u in unlocked)
                assert entry[f"{flag}_rate"] == pytest.approx(sum(unlocked) / episodes)
            assert entry["crafter_score"] == pytest.approx(evaluation_crafter_score(entry))

    def test_summary_and_logs_hold_the_score(self, crafter_run):
        run_dir, _, summary = crafter_run
        final, baseline = summary["final_eval"], summary["random_baseline"]
        assert (
            summary["final_eval_crafter_score"] == final["crafter_score"] == _evaluations(run_dir)[-1]["crafter_score"]
        )
        assert summary["final_eval_achievement_wake_up_rate"] == final["achievement_wake_up_rate"]
        assert baseline["crafter_score"] == pytest.approx(evaluation_crafter_score(baseline))
        scalars = run_dir / "logs" / "scalars"
        for name in (
            "eval/crafter_score",
            "eval/achievement_collect_wood_rate",
            "final_eval/crafter_score",
            "random_baseline/crafter_score",
        ):
            assert (scalars / f"{name}.csv").is_file(), name
