"""Train R2-Dreamer (or a baseline) on DMC or Meta-World with TorchRL collectors and replay buffers.

Usage::

    python examples/r2dreamer_dmc.py preset=cpu_demo             # ~14 minutes on a 2-core CPU
    python examples/r2dreamer_dmc.py preset=paper                 # the paper's setting (GPU)
    python examples/r2dreamer_dmc.py preset=subtle                # reacher_subtle, paper setting
    python examples/r2dreamer_dmc.py env.task=cheetah_run model/method=dreamer seed=1
    python examples/r2dreamer_dmc.py env=metaworld env.task=door-open-v3 device=cuda
    python examples/r2dreamer_dmc.py preset=metaworld_cpu_demo    # a short Meta-World run on CPU
    python examples/r2dreamer_dmc.py env=crafter device=cuda      # Crafter, the authors' settings
    python examples/r2dreamer_dmc.py preset=crafter_cpu_demo      # a short Crafter run on CPU
    python examples/r2dreamer_dmc.py preset=atari100k env.task=atari_ms_pacman  # Atari 100k (GPU)
    python examples/r2dreamer_dmc.py preset=atari100k_cpu_demo    # a short Atari (Breakout) run on CPU
    python examples/r2dreamer_dmc.py env=memorymaze env.task=memory_maze_15x15 device=cuda
    python examples/r2dreamer_dmc.py preset=memorymaze_cpu_demo   # a short Memory Maze run on CPU
    python examples/r2dreamer_dmc.py resume=runs/walker_walk/r2dreamer/seed0_...
    python examples/r2dreamer_dmc.py -m sweep=dmc_vision hydra/launcher=slurm hydra.launcher.partition=gpu
    python examples/r2dreamer_dmc.py -m sweep=metaworld hydra/launcher=ray_cluster   # an existing Ray cluster

A sweep (``-m sweep=dmc_vision|dmc_subtle|metaworld``, the paper's grids) puts each run in
``sweeps/<sweep>/<task>/<method>/seed<seed>`` with ``resume=auto``: rerunning the same command skips
the finished runs and continues the others from their newest checkpoint (README, "Running the
paper's experiments on a cluster").

Every setting and its default come from the dataclasses (``torchrl_r2.R2DreamerConfig`` for
``model.*``, with ``model/method=<name>`` choosing the method's settings, and
``torchrl_r2.training.RunConfig`` for the rest), registered as the recipe's
schema; ``configs/`` holds only the suites (``env=dmc|metaworld|atari100k|crafter|memorymaze``) and the presets. The run
directory holds config.json, eval.jsonl, curve.png, videos/, logs/ (the TorchRL logger) and
checkpoints/ (resumable); on Meta-World the evaluations also log the success rate.
"""

from __future__ import annotations

import logging
import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from torchrl_r2.training.recipe import method_modules_in, register_recipe, train_or_resume
from torchrl_r2.training.run_config import configs_from_dict

register_recipe(method_modules=method_modules_in(sys.argv[1:]))  # methods from outside: model.method_modules=[...]


@hydra.main(version_base="1.3", config_path="configs", config_name="config")
def main(cfg: DictConfig) -> None:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    model, train = configs_from_dict(
        OmegaConf.to_container(cfg, resolve=True), run_dir=HydraConfig.get().runtime.output_dir
    )
    summary = train_or_resume(model, train)  # resume=auto: skip a finished run, continue an unfinished one
    logging.info("done: %s", summary)


if __name__ == "__main__":
    main()
