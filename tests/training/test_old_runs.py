"""Run directories written by earlier layouts still load and resume.

``data/old_run/config.json`` is the ``config.json`` that torchrl-r2 at a8fcae8 wrote (a flat ``"train"``
entry, before the grouped run config), ``data/grouped_run/config.json`` the one 64d8622 wrote (the
grouped run config, with ``model.rep_loss`` and every method's settings nested): each directory's
``README.md`` gives the settings. The test trains the same run with today's code, then puts the run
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
    RunConfig,
    RunEnvSettings,
    Trainer,
    TrainSettings,
)
from torchrl_r2.training.run_config import configs_from_dict  # noqa: E402
from torchrl_r2.training.saved_configs import FLAT_NAMES  # noqa: E402

DATA = Path(__file__).parent / "data"
#: Each saved layout -> the model config that wrote it.
LAYOUTS = {
    "old_run": R2DreamerConfig(size="tiny", imagination_horizon=2, warmup_updates=0),
    "grouped_run": R2DreamerConfig(
        size="tiny", method={"name": "infonce", "lambda_infonce": 2.0}, imagination_horizon=2, warmup_updates=0
    ),
}
MODEL = LAYOUTS["old_run"]


def _old_config(run_dir: Path, layout: str = "old_run") -> dict:
    return json.loads((DATA / layout / "config.json").read_text().replace("RUN_DIR", str(run_dir)))


def _grouped(run_dir: Path, steps: int = 40, **changes) -> RunConfig:
    """The old run's settings, written in the grouped layout."""
    return RunConfig(
        env=RunEnvSettings(task="cartpole_balance", from_pixels=False, time_limit=60, num_envs=1),
        train=TrainSettings(
            steps=steps, steps_per_collect=10, batch_size=2, batch_length=4, train_ratio=8, replay_capacity=200
        ),
        eval=EvalSettings(every=20, episodes=1, final_episodes=1, video_every=0),
        logger=LoggerSettings(log_every=40, backend="none"),
        checkpoint=CheckpointSettings(every=40),
        threads=1,
        progress=False,
        seed=3,
        run_dir=str(run_dir),
        **changes,
    )


def _write_old_format(run_dir: Path, layout: str) -> None:
    old = _old_config(run_dir, layout)
    (run_dir / "config.json").write_text(json.dumps(old, indent=2))
    saved = {key: value for key, value in old.items() if key != "resolved"}
    for state_file in (run_dir / "checkpoints").glob("step_*/state.pt"):
        content = torch.load(state_file, weights_only=True)
        content["state"]["config"] = saved
        torch.save(content, state_file)


@pytest.fixture(scope="module", params=sorted(LAYOUTS))
def old_run(request, tmp_path_factory):
    layout = request.param
    run_dir = tmp_path_factory.mktemp(layout) / "run"
    trainer = Trainer(LAYOUTS[layout], _grouped(run_dir))
    trainer.run()
    _write_old_format(run_dir, layout)
    return run_dir, trainer, layout


def test_the_fixtures_are_the_old_layouts():
    old = _old_config(Path("/run"))
    assert set(old) == {"model", "train", "resolved"}
    assert {"frames", "eval_every", "keep_checkpoints", "env_backend", "logger"} <= set(old["train"])
    assert set(old["train"]) == set(FLAT_NAMES)  # every old field has its recipe path
    grouped = _old_config(Path("/run"), "grouped_run")
    assert grouped["model"]["rep_loss"] == "infonce" and "dreamer_pro" in grouped["model"]
    assert "lambda_reward" in grouped["model"] and "loss_weights" not in grouped["model"]
    for layout, model in LAYOUTS.items():
        assert configs_from_saved(_old_config(Path("/run"), layout)) == (model, _grouped(Path("/run")))


def test_analysis_reads_an_old_run(old_run):
    run_dir, trainer, layout = old_run
    config = read_config(run_dir)
    assert (config["env"]["task"], config["train"]["steps"], config["checkpoint"]["keep"]) == (
        "cartpole_balance",
        40,
        2,
    )
    assert run_identity(run_dir) == (LAYOUTS[layout].method.name, "cartpole_balance", 3)
    agent, model, train = load_agent(run_dir)
    assert (model, train) == (LAYOUTS[layout], _grouped(run_dir))
    for loaded, trained in zip(agent.nets.parameters(), trainer.agent.nets.parameters()):
        torch.testing.assert_close(loaded, trained.detach())


def test_an_old_run_resumes(old_run, tmp_path):
    original, trainer, layout = old_run
    # A copy, rewritten to name its own directory: the other tests read the old run as it was, in any order.
    run_dir = shutil.copytree(original, tmp_path / "run")
    _write_old_format(run_dir, layout)
    _, recipe = configs_from_dict({"resume": str(run_dir)})
    assert recipe.run_dir == str(run_dir)  # resuming continues in the run's own directory
    model, _ = configs_from_saved(json.loads((run_dir / "config.json").read_text()))
    resumed = Trainer(model, _grouped(run_dir, steps=60, resume=str(run_dir)))
    assert (resumed.frames, resumed.updates) == (trainer.frames, trainer.updates)
    summary = resumed.run()
    assert summary["frames"] >= 60 and summary["updates"] > trainer.updates
    saved = json.loads((run_dir / "config.json").read_text())
    assert saved["train"]["steps"] == 60 and saved["model"]["method"]["name"] == model.method.name  # today's layout
