"""Train R2-Dreamer (or a baseline) on a Meta-World MT1 task from pixels.

The same loop as ``r2dreamer_dmc.py`` (:class:`torchrl_r2.training.Trainer`, which
builds the env by its name), with the Meta-World defaults of
``configs/metaworld.yaml``. Evaluation logs ``eval/success_rate`` (fraction of
episodes with a success at any step) next to ``eval/return``.

Usage::

    python examples/r2dreamer_metaworld.py preset=metaworld_cpu_demo    # short CPU run
    python examples/r2dreamer_metaworld.py env.task=door-open-v3 device=cuda seed=1
    python examples/r2dreamer_metaworld.py resume=runs/metaworld/assembly-v3/r2dreamer/seed0_...

The run directory holds config.json, eval.jsonl (returns and successes), curve.png,
videos/, logs/ (the TorchRL logger) and checkpoints/ (resumable).
"""
from __future__ import annotations

import logging

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from torchrl_r2.training import Trainer
from torchrl_r2.training.config import configs_from_dict


@hydra.main(version_base="1.3", config_path="configs", config_name="metaworld")
def main(cfg: DictConfig) -> None:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    model, train = configs_from_dict(
        OmegaConf.to_container(cfg, resolve=True), run_dir=HydraConfig.get().runtime.output_dir
    )
    summary = Trainer(model, train).run()
    logging.info("done: %s", summary)


if __name__ == "__main__":
    main()
