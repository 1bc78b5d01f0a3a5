"""The Trainer and examples/r2dreamer_dmc.py env=metaworld on Meta-World: eval success rate next to the return."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
import torchrl  # noqa: E402,F401  (torchrl before metaworld)

pytest.importorskip("metaworld")

from torchrl_r2 import R2DreamerConfig  # noqa: E402
from torchrl_r2.training import Trainer  # noqa: E402

SCRIPT = Path(__file__).resolve().parents[2] / "examples" / "r2dreamer_dmc.py"


def _evaluations(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "eval.jsonl").read_text().splitlines()]


def _check_success_entries(evals: list[dict], episodes: int) -> None:
    for entry in evals:
        assert len(entry["successes"]) == len(entry["returns"]) == episodes
        assert all(isinstance(s, bool) for s in entry["successes"])
        assert entry["success_rate"] == pytest.approx(sum(entry["successes"]) / episodes)


def test_trainer_logs_eval_success_rate(tmp_path, smoke_train_config):
    model = R2DreamerConfig(size="tiny", imagination_horizon=3, warmup_updates=0, lr=1e-3)
    train = smoke_train_config(
        "reach-v3",
        tmp_path,
        from_pixels=False,  # the state vector: no rendering, so this stays fast
        time_limit=40,
        frames=120,
        train_ratio=8,
        eval_every=100,
        eval_episodes=2,
        final_episodes=2,
        random_baseline=True,
        random_episodes=4,
        log_every=100,
        checkpoint_every=1000,
    )
    summary = Trainer(model, train).run()
    evals = _evaluations(tmp_path)
    assert [e["frames"] for e in evals] == [0, 100, 120]
    _check_success_entries(evals, episodes=2)
    assert summary["final_eval_success_rate"] == summary["final_eval"]["success_rate"] == evals[-1]["success_rate"]
    assert summary["random_baseline"]["success_rate"] in (0.0, 0.25, 0.5, 0.75, 1.0)
    assert summary["random_baseline"]["episodes"] == 4
    assert summary["updates"] > 0
    assert (tmp_path / "logs" / "scalars" / "eval" / "success_rate.csv").is_file()


@pytest.mark.slow
def test_metaworld_example_runs_from_pixels(tmp_path):
    overrides = [
        "env=metaworld",
        "env.task=reach",
        "env.num_envs=1",
        "env.time_limit=60",
        "model.size=tiny",
        "model.encoder=torchrl",
        "model.imagination_horizon=3",
        "model.warmup_updates=0",
        "train.steps=200",
        "train.batch_size=2",
        "train.batch_length=8",
        "train.train_ratio=8",
        "train.steps_per_collect=10",
        "train.replay_capacity=1000",
        "eval.every=200",
        "eval.episodes=1",
        "eval.final_episodes=1",
        "eval.video_every=1",
        "logger.log_every=100",
        "checkpoint.every=1000",
        f"run_dir={tmp_path}",
        "threads=1",
        "progress=false",
    ]
    subprocess.run([sys.executable, str(SCRIPT), *overrides], check=True, timeout=600, capture_output=True)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["frames"] >= 200 and summary["updates"] > 0
    assert summary["final_eval_success_rate"] in (0.0, 1.0)
    _check_success_entries(_evaluations(tmp_path), episodes=1)
    assert (tmp_path / "curve.png").is_file() and list((tmp_path / "videos").glob("*.gif"))
    assert json.loads((tmp_path / "config.json").read_text())["env"]["time_limit"] == 60
