"""Sweeps through real launchers: submitit's local executor and a local Ray cluster, then the figures command.

Each sweep is two tiny proprio runs of the recipe (``sweep=dmc_vision`` narrowed on the command
line, 200 frames each), launched as ``python examples/r2dreamer_dmc.py -m ...`` in a subprocess.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("dm_control")
pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
pytest.importorskip("rliable")

from torchrl_r2.analysis import figures  # noqa: E402
from torchrl_r2.training.checkpoint import checkpoint_order, write_text_atomic  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "examples" / "r2dreamer_dmc.py"
#: Two jobs of a few seconds each: cartpole_balance from its state vector, the tiny model, 200 frames,
#: a checkpoint every 100 frames, evaluations at frame 0 and at the end only.
TINY = [
    "sweep=dmc_vision",
    "env.task=cartpole_balance",
    "model/method=r2dreamer",
    "seed=0,1",
    "device=cpu",
    "env.from_pixels=false",
    "env.num_envs=1",
    "env.time_limit=40",
    "model.size=tiny",
    "model.warmup_updates=0",
    "train.steps=200",
    "train.batch_size=2",
    "train.batch_length=8",
    "train.steps_per_collect=10",
    "train.train_ratio=2",
    "train.replay_capacity=1000",
    "eval.every=1000",
    "eval.episodes=1",
    "eval.final_episodes=1",
    "eval.video_every=0",
    "checkpoint.every=100",
    "logger.backend=none",
    "threads=1",
    "progress=false",
]


def _sweep(sweep_dir: Path, *launcher: str) -> subprocess.CompletedProcess:
    env = {
        **os.environ,
        "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
        "OMP_NUM_THREADS": "1",
        "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
    }
    result = subprocess.run(
        [sys.executable, str(SCRIPT), "-m", *launcher, f"hydra.sweep.dir={sweep_dir}", *TINY],
        capture_output=True,
        text=True,
        timeout=400,
        env=env,
        cwd=sweep_dir.parent,
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return result


def _runs(sweep_dir: Path) -> dict[int, Path]:
    return {seed: sweep_dir / "cartpole_balance" / "r2dreamer" / f"seed{seed}" for seed in (0, 1)}


def _summary(run: Path) -> dict:
    return json.loads((run / "summary.json").read_text())


def _check_finished(sweep_dir: Path) -> None:
    for seed, run in _runs(sweep_dir).items():
        summary = _summary(run)
        assert summary["frames"] == 200 and summary["updates"] > 0, run
        config = json.loads((run / "config.json").read_text())
        assert (config["seed"], config["run_dir"]) == (seed, str(run))


@pytest.fixture(scope="module")
def submitit_sweep(tmp_path_factory) -> Path:
    sweep_dir = tmp_path_factory.mktemp("sweeps") / "dmc_vision"
    _sweep(sweep_dir, "hydra/launcher=submitit_local")
    return sweep_dir


def test_a_submitit_local_sweep_puts_each_run_in_its_own_fixed_directory(submitit_sweep):
    _check_finished(submitit_sweep)
    assert (submitit_sweep / "multirun.yaml").is_file() and (submitit_sweep / ".submitit").is_dir()


def test_the_figures_command_scores_the_sweep(submitit_sweep, tmp_path):
    out = tmp_path / "figures"
    result = figures.main([str(submitit_sweep), "--out", str(out), "--points", "3", "--reps", "200"])
    finals = [_summary(run)["final_eval_return"] for run in _runs(submitit_sweep).values()]
    # scores.csv: one task x one method, the mean and population std of the two seeds' final returns.
    with open(out / "scores.csv") as handle:
        (row,) = list(csv.DictReader(handle))
    assert (row["suite"], row["task"], row["method"], row["runs"], row["seeds"]) == (
        "dmc",
        "cartpole_balance",
        "r2dreamer",
        "2",
        "0 1",
    )
    assert float(row["mean"]) == pytest.approx(np.mean(finals))
    assert float(row["std"]) == pytest.approx(np.std(finals))
    assert float(row["normalised_mean"]) == pytest.approx(np.mean(finals) / 1000)
    with open(out / "runs.csv") as handle:
        assert sorted(float(run["score"]) for run in csv.DictReader(handle)) == pytest.approx(
            sorted(value / 1000 for value in finals)
        )
    assert "| cartpole_balance |" in (out / "scores.md").read_text()
    # rliable: with one task, mean = median = IQM (of two runs) = the mean normalised score.
    aggregates = json.loads((out / "aggregates_dmc.json").read_text())
    assert aggregates == result["aggregates"]["dmc"]
    assert aggregates["runs"]["r2dreamer"]["seeds"] == [0, 1]
    estimates = aggregates["estimates"]["r2dreamer"]
    for name in ("iqm", "mean", "median"):
        assert estimates[name]["value"] == pytest.approx(np.mean(finals) / 1000)
        assert estimates[name]["low"] <= estimates[name]["value"] <= estimates[name]["high"]
    assert estimates["optimality_gap"]["value"] == pytest.approx(1 - np.mean(np.minimum(finals, 1000)) / 1000)
    assert "| r2dreamer | 2 |" in (out / "aggregates.md").read_text()
    for name in ("tasks.png", "aggregate.png", "intervals_dmc.png", "profiles_dmc.png"):
        assert (out / name).stat().st_size > 1000
    assert result["unfinished"] == []


def _interrupt_after_the_first_checkpoint(run: Path) -> Path:
    """Leave ``run`` as a kill between its checkpoints at 100 and 200 frames would: no summary, latest = 100."""
    checkpoints = sorted((p for p in (run / "checkpoints").iterdir() if checkpoint_order(p)), key=checkpoint_order)
    first = next(p for p in checkpoints if checkpoint_order(p)[0] == 100)
    for later in checkpoints:
        if checkpoint_order(later)[0] > 100:
            shutil.rmtree(later)
    write_text_atomic(run / "checkpoints" / "latest", first.name)
    (run / "summary.json").unlink()
    return first


def test_rerunning_the_sweep_skips_finished_runs_and_resumes_the_interrupted_one(submitit_sweep, tmp_path):
    sweep_dir = tmp_path / "dmc_vision"
    shutil.copytree(submitit_sweep, sweep_dir)
    finished, interrupted = _runs(sweep_dir)[0], _runs(sweep_dir)[1]
    before = (finished / "summary.json").stat().st_mtime_ns, sorted(os.listdir(finished / "checkpoints"))
    _interrupt_after_the_first_checkpoint(interrupted)

    _sweep(sweep_dir, "hydra/launcher=submitit_local")

    # The finished run was skipped: nothing in it was rewritten.
    assert ((finished / "summary.json").stat().st_mtime_ns, sorted(os.listdir(finished / "checkpoints"))) == before
    assert "finished already" in (finished / "r2dreamer_dmc.log").read_text()
    # The interrupted one continued from its 100-frame checkpoint to the end.
    log = (interrupted / "r2dreamer_dmc.log").read_text()
    assert "resumed from" in log and "at frame 100" in log
    summary = _summary(interrupted)
    assert summary["frames"] == 200
    assert max(checkpoint_order(p)[0] for p in (interrupted / "checkpoints").iterdir() if checkpoint_order(p)) == 200


@pytest.mark.slow  # the launcher path is covered fast by the submitit sweeps above; Ray's start takes 30 s
def test_a_local_ray_cluster_sweep(tmp_path):
    pytest.importorskip("hydra_plugins.hydra_ray_launcher")
    sweep_dir = tmp_path / "dmc_vision"
    _sweep(
        sweep_dir,
        "hydra/launcher=ray",
        "+hydra.launcher.ray.init.num_cpus=2",
        "+hydra.launcher.ray.init.include_dashboard=false",
    )
    _check_finished(sweep_dir)
