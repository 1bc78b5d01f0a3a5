"""The sweep presets hold the paper's grids, and the launcher configs compose."""

from __future__ import annotations

from pathlib import Path

import pytest

hydra = pytest.importorskip("hydra")
from omegaconf import OmegaConf  # noqa: E402

from torchrl_r2.envs import DMC_SUBTLE_TASKS, DMC_TASKS, METAWORLD_TASKS  # noqa: E402
from torchrl_r2.methods import method_names  # noqa: E402
from torchrl_r2.training.recipe import register_recipe  # noqa: E402
from torchrl_r2.training.run_config import configs_from_dict  # noqa: E402

CONFIGS = Path(__file__).resolve().parents[2] / "examples" / "configs"
SWEEPS = {"dmc_vision": DMC_TASKS, "dmc_subtle": DMC_SUBTLE_TASKS, "metaworld": METAWORLD_TASKS}
#: The paper's comparison: R2-Dreamer and its three baselines (the "none" ablation has its own preset).
PAPER_METHODS = ("r2dreamer", "dreamer", "infonce", "dreamerpro")


def _compose(*overrides: str):
    register_recipe()
    with hydra.initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
        return hydra.compose(config_name="config", overrides=list(overrides), return_hydra_config=True)


@pytest.mark.parametrize("sweep", sorted(SWEEPS))
def test_each_sweep_is_the_papers_grid(sweep):
    cfg = _compose(f"sweep={sweep}")
    params = {key: str(value).split(",") for key, value in cfg.hydra.sweeper.params.items()}
    assert sorted(params) == ["env.task", "model/method", "seed"]
    assert sorted(params["env.task"]) == sorted(SWEEPS[sweep])
    assert tuple(params["model/method"]) == PAPER_METHODS and set(PAPER_METHODS) <= set(method_names())
    assert params["seed"] == ["0", "100", "200", "300", "400"]  # the reference's five seeds
    assert cfg.hydra.sweep.dir == f"sweeps/{sweep}"
    assert OmegaConf.select(cfg, "hydra.sweep.subdir", throw_on_resolution_failure=False) is not None
    job = OmegaConf.to_container(cfg, resolve=False)
    job.pop("hydra")
    _, train = configs_from_dict(job, run_dir="/tmp/sweep/job")
    assert (train.resume, train.device) == ("auto", "cuda")
    assert (train.env.time_limit, train.train.steps) == (
        (500, 1_010_000) if sweep == "metaworld" else (1000, 1_010_000)
    )


def test_sweep_runs_have_fixed_directories():
    cfg = _compose("env.task=walker_walk", "seed=100", "model/method=dreamer")
    assert cfg.hydra.sweep.subdir == "walker_walk/dreamer/seed100"


def test_the_slurm_launcher_config():
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    launcher = _compose("hydra/launcher=slurm", "hydra.launcher.partition=gpu").hydra.launcher
    assert launcher._target_.endswith("SlurmLauncher")
    assert (launcher.gpus_per_node, launcher.cpus_per_task, launcher.partition) == (1, 16, "gpu")
    assert launcher.max_num_timeout > 0 and launcher.timeout_min == 2880


def test_the_ray_cluster_launcher_config():
    pytest.importorskip("hydra_plugins.hydra_ray_launcher")
    launcher = _compose("hydra/launcher=ray_cluster").hydra.launcher
    assert launcher._target_.endswith("RayLauncher")
    assert (launcher.ray.init.address, launcher.ray.remote.num_gpus) == ("auto", 1)
