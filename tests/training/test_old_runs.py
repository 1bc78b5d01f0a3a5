"""Run directories written before the grouped run config (a flat ``"train"`` entry) still load and resume.

``data/old_run/config.json`` is the ``config.json`` that torchrl-r2 at a8fcae8 wrote for the settings
below (``data/old_run/README.md``). The test trains the same run with today's code, then puts the run
directory back into the old format: that ``config.json``, and the same config (without ``"resolved"``)
in every checkpoint's ``state.pt``.
"""
from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
import torch  # noqa: E402
import torchrl  # noqa: E402,F401  (torchrl before dm_control)

pytest.importorskip("dm_control")

from torchrl_r2 import R2DreamerConfig  # noqa: E402
from torchrl_r2.analysis.runs import configs_from_saved, load_agent, read_config, run_identity  # noqa: E402
from torchrl_r2.training import (  # noqa: E402
    CheckpointSettings,
    EvalSettings,
    LoggerSettings,
    RunEnvSettings,
    TrainConfig,
    Trainer,
    TrainSettings,
)
from torchrl_r2.training.run_config import FLAT_NAMES, configs_from_dict  # noqa: E402

OLD_RUN = Path(__file__).parent / "data" / "old_run"
MODEL = R2DreamerConfig(size="tiny", imagination_horizon=2, warmup_updates=0)


def _old_config(run_dir: Path) -> dict:
    return json.loads((OLD_RUN / "config.json").read_text().replace("RUN_DIR", str(run_dir)))


def _grouped(run_dir: Path, steps: int = 40, **changes) -> TrainConfig:
    """The old run's settings, written in the grouped layout."""
    return TrainConfig(
        env=RunEnvSettings(task="cartpole_balance", from_pixels=False, time_limit=60, num_envs=1),
        train=TrainSettings(steps=steps, steps_per_collect=10, batch_size=2, batch_length=4, train_ratio=8,
                            replay_capacity=200),
        eval=EvalSettings(every=20, episodes=1, final_episodes=1, video_every=0),
        logger=LoggerSettings(log_every=40, backend="none"),
        checkpoint=CheckpointSettings(every=40),
        threads=1, progress=False, seed=3, run_dir=str(run_dir), **changes,
    )


def _write_old_format(run_dir: Path) -> None:
    old = _old_config(run_dir)
    (run_dir / "config.json").write_text(json.dumps(old, indent=2))
    saved = {key: value for key, value in old.items() if key != "resolved"}
    for state_file in (run_dir / "checkpoints").glob("step_*/state.pt"):
        content = torch.load(state_file, weights_only=True)
        content["state"]["config"] = saved
        torch.save(content, state_file)


@pytest.fixture(scope="module")
def old_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("old") / "run"
    trainer = Trainer(MODEL, _grouped(run_dir))
    trainer.run()
    _write_old_format(run_dir)
    return run_dir, trainer


def test_the_fixture_is_the_old_flat_layout():
    old = _old_config(Path("/run"))
    assert set(old) == {"model", "train", "resolved"}
    assert {"frames", "eval_every", "keep_checkpoints", "env_backend", "logger"} <= set(old["train"])
    assert set(old["train"]) == set(FLAT_NAMES)  # every old field has its recipe path
    assert configs_from_saved(old) == (MODEL, _grouped(Path("/run")))


def test_analysis_reads_an_old_run(old_run):
    run_dir, trainer = old_run
    config = read_config(run_dir)
    assert (config["env"]["task"], config["train"]["steps"], config["checkpoint"]["keep"]) == ("cartpole_balance", 40, 2)
    assert run_identity(run_dir) == ("r2dreamer", "cartpole_balance", 3)
    agent, model, train = load_agent(run_dir)
    assert (model, train) == (MODEL, _grouped(run_dir))
    for loaded, trained in zip(agent.nets.parameters(), trainer.agent.nets.parameters()):
        torch.testing.assert_close(loaded, trained.detach())


def test_an_old_run_resumes(old_run, tmp_path):
    original, trainer = old_run
    # A copy, rewritten to name its own directory: the other tests read the old run as it was, in any order.
    run_dir = shutil.copytree(original, tmp_path / "run")
    _write_old_format(run_dir)
    _, recipe = configs_from_dict({"resume": str(run_dir)})
    assert recipe.run_dir == str(run_dir)  # resuming continues in the run's own directory
    resumed = Trainer(MODEL, _grouped(run_dir, steps=60, resume=str(run_dir)))
    assert (resumed.frames, resumed.updates) == (trainer.frames, trainer.updates)
    summary = resumed.run()
    assert summary["frames"] >= 60 and summary["updates"] > trainer.updates
    assert read_config(run_dir)["train"]["steps"] == 60  # the resumed run writes the grouped layout


def test_the_old_module_and_flat_names_answer_for_one_release():
    from torchrl_r2.training import config as old_module

    with pytest.deprecated_call(match="torchrl_r2.training.run_config"):
        assert old_module.TrainConfig is TrainConfig
    with pytest.deprecated_call(match="from_flat is deprecated"):
        flat = TrainConfig.from_flat(task="cartpole_balance", from_pixels=False, time_limit=60, frames=40,
                                     num_envs=1, steps_per_collect=10, batch_size=2, batch_length=4, train_ratio=8,
                                     replay_capacity=200, eval_every=20, eval_episodes=1, final_episodes=1,
                                     video_every=0, log_every=40, checkpoint_every=40, logger="none", threads=1,
                                     progress=False, seed=3, run_dir="/run")
    assert flat == _grouped(Path("/run"))
    with pytest.deprecated_call(match="recipe_keys is deprecated"):
        assert old_module.recipe_keys() == FLAT_NAMES
