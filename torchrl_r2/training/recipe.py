"""The Hydra recipe: its schema, registered from the dataclasses (one source for every default), and its job.

:func:`register_recipe` stores the tree of :func:`~torchrl_r2.training.run_config.recipe_defaults`
in Hydra's ``ConfigStore``: ``model`` is :class:`~torchrl_r2.R2DreamerConfig` itself
(a structured config, its methods' settings nested: ``model.dreamer_pro.shift``), the
other groups are the fields of :class:`~torchrl_r2.training.TrainConfig` where their
metadata places them (``env.task``, ``train.steps``, ``eval.every``, ``seed``). The
YAML files of ``examples/configs/`` only compose it and state differences: the
suite (``env=dmc|metaworld``) and presets. Hydra refuses an override of a name the
schema lacks, and :func:`~torchrl_r2.training.run_config.configs_from_dict` turns the
composed config into the two dataclasses, which validate every value. Each job of the
recipe then runs :func:`train_or_resume`.
"""
from __future__ import annotations

import logging
from pathlib import Path

from hydra.core.config_store import ConfigStore

from torchrl_r2.config import R2DreamerConfig
from torchrl_r2.training.autoresume import AUTO, finished_summary, resolve_auto_resume
from torchrl_r2.training.run_config import TrainConfig, recipe_defaults
from torchrl_r2.training.trainer import Trainer

__all__ = ["RECIPE", "register_recipe", "train_or_resume"]

log = logging.getLogger(__name__)

#: The name the recipe's YAML puts first in its defaults list.
RECIPE = "recipe"


def register_recipe(name: str = RECIPE) -> None:
    """Store the recipe's schema in Hydra's ``ConfigStore`` under ``name`` (call before ``hydra.main`` runs).

    Examples:
        >>> from hydra.core.config_store import ConfigStore
        >>> register_recipe()
        >>> node = ConfigStore.instance().load("recipe.yaml").node
        >>> node.model.rep_loss, node.model.dreamer_pro.num_prototypes, node.train.steps, node.run_dir
        ('r2dreamer', 2500, 1010000, None)
    """
    tree = recipe_defaults()
    tree["model"] = R2DreamerConfig.recipe_schema()  # typed: Hydra checks model.* overrides against it
    ConfigStore.instance().store(name=name, node=tree)


def train_or_resume(model_config: R2DreamerConfig, config: TrainConfig) -> dict:
    """Run a :class:`~torchrl_r2.training.Trainer`, or with ``resume="auto"`` skip a finished run.

    The recipe (``examples/r2dreamer_dmc.py``) calls it for each of its jobs, so a rerun
    sweep skips its finished runs and continues the others (see the module's docstring).

    Args:
        model_config (R2DreamerConfig): The learner's settings.
        config (TrainConfig): The run's settings; ``resume="auto"`` applies the rule of
            :func:`~torchrl_r2.training.autoresume.run_state`, any other value is passed
            to the Trainer as it is.

    Returns:
        The run's summary (:meth:`~torchrl_r2.training.Trainer.run`); for a skipped
        finished run, the ``summary.json`` it wrote then.

    Examples:
        Training needs an env, so this is a sketch::

            config = TrainConfig(env=RunEnvSettings(task="cartpole_balance"), run_dir="sweeps/demo/run0",
                                 resume="auto")
            train_or_resume(R2DreamerConfig(size="tiny"), config)  # trains
            train_or_resume(R2DreamerConfig(size="tiny"), config)  # skipped: summary.json is there
    """
    if config.resume == AUTO:
        summary = finished_summary(Path(config.run_dir), config.train.steps)
        if summary is not None:
            log.info("%s finished already (%d frames, summary.json): skipped", config.run_dir, summary["frames"])
            return summary
        config = resolve_auto_resume(config)
        log.info("%s: %s", config.run_dir, f"resuming from {config.resume}" if config.resume else "new run")
    return Trainer(model_config, config).run()
