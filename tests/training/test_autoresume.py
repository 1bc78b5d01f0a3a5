"""resume="auto": finished runs are skipped, unfinished ones resume from their newest checkpoint, new ones start."""

from __future__ import annotations

import json

import pytest
import torch
from tensordict import TensorDict

from run_configs import train_config
from torchrl_r2 import R2DreamerConfig
from torchrl_r2.training import RunConfig, RunEnvSettings, TrainSettings, autoresume
from torchrl_r2.training.autoresume import resolve_auto_resume, run_state
from torchrl_r2.training.checkpoint import save_checkpoint
from torchrl_r2.training.recipe import train_or_resume
from torchrl_r2.training.replay import make_replay_buffer
from torchrl_r2.training.run_config import configs_from_dict


def _config(run_dir, **fields) -> RunConfig:
    return train_config(task="cartpole_balance", run_dir=str(run_dir), frames=200, resume="auto", **fields)


def _checkpoint(run_dir, frames: int) -> None:
    buffer = make_replay_buffer(40, slice_length=4)
    buffer.extend(TensorDict({"x": torch.arange(6.0)}, [6]))
    save_checkpoint(run_dir, frames, {"frames": frames}, buffer)


def _summary(run_dir, frames: int) -> dict:
    summary = {"frames": frames, "final_eval_return": 12.5}
    (run_dir / "summary.json").write_text(json.dumps(summary))
    return summary


class _NoTrainer:
    """Stands in for the Trainer: records the config it was given instead of training."""

    built: list[RunConfig] = []

    def __init__(self, model, train):
        type(self).built.append(train)

    def run(self) -> dict:
        return {"trained": True}


@pytest.fixture
def no_trainer(monkeypatch):
    from torchrl_r2.training import recipe

    _NoTrainer.built = []
    monkeypatch.setattr(recipe, "Trainer", _NoTrainer)
    return _NoTrainer


class TestRunState:
    def test_new_unfinished_finished(self, tmp_path):
        assert run_state(tmp_path / "missing", 200) == "new"
        _checkpoint(tmp_path, 100)
        assert run_state(tmp_path, 200) == "unfinished"
        _summary(tmp_path, 200)
        assert run_state(tmp_path, 200) == "finished"
        # More frames asked of a finished run: it trains on from its checkpoint.
        assert run_state(tmp_path, 400) == "unfinished"

    def test_resolve_points_at_the_run_directory_only_when_it_has_a_checkpoint(self, tmp_path):
        assert resolve_auto_resume(_config(tmp_path)).resume == ""
        _checkpoint(tmp_path, 100)
        assert resolve_auto_resume(_config(tmp_path)).resume == str(tmp_path)
        explicit = RunConfig(env=RunEnvSettings(task="cartpole_balance"), run_dir=str(tmp_path), resume="/elsewhere")
        assert resolve_auto_resume(explicit) is explicit


class TestTrainOrResume:
    def test_a_finished_run_is_skipped_without_building_anything(self, tmp_path, no_trainer):
        _checkpoint(tmp_path, 200)
        summary = _summary(tmp_path, 200)
        assert train_or_resume(R2DreamerConfig(size="tiny"), _config(tmp_path)) == summary
        assert no_trainer.built == []

    def test_an_unfinished_run_resumes_from_its_own_directory(self, tmp_path, no_trainer):
        _checkpoint(tmp_path, 100)
        assert train_or_resume(R2DreamerConfig(size="tiny"), _config(tmp_path)) == {"trained": True}
        (built,) = no_trainer.built
        assert (built.resume, built.run_dir) == (str(tmp_path), str(tmp_path))

    def test_a_new_run_starts_fresh(self, tmp_path, no_trainer):
        train_or_resume(R2DreamerConfig(size="tiny"), _config(tmp_path / "run"))
        assert no_trainer.built[0].resume == ""

    def test_without_auto_the_config_goes_to_the_trainer_as_it_is(self, tmp_path, no_trainer):
        _summary(tmp_path, 200)
        config = RunConfig(
            env=RunEnvSettings(task="cartpole_balance"), train=TrainSettings(steps=200), run_dir=str(tmp_path)
        )
        train_or_resume(R2DreamerConfig(size="tiny"), config)
        assert no_trainer.built == [config]


def test_the_recipe_keeps_hydras_run_directory_for_auto(tmp_path):
    _, train = configs_from_dict({"resume": "auto"}, run_dir=str(tmp_path / "sweep" / "job"))
    assert (train.resume, train.run_dir) == ("auto", str(tmp_path / "sweep" / "job"))


def test_auto_is_documented_where_it_is_set():
    assert autoresume.AUTO == "auto" and "auto" in RunConfig.__doc__
