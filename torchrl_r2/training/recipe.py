"""The Hydra recipe's schema, registered from the dataclasses (one source for every default).

:func:`register_recipe` stores the tree of :func:`~torchrl_r2.training.config.recipe_defaults`
in Hydra's ``ConfigStore``: ``model`` is :class:`~torchrl_r2.R2DreamerConfig` itself
(a structured config, its methods' settings nested: ``model.dreamer_pro.shift``), the
other groups are the fields of :class:`~torchrl_r2.training.TrainConfig` where their
metadata places them (``env.task``, ``train.steps``, ``eval.every``, ``seed``). The
YAML files of ``examples/configs/`` only compose it and state differences: the
suite (``env=dmc|metaworld``) and presets. Hydra refuses an override of a name the
schema lacks, and :func:`~torchrl_r2.training.config.configs_from_dict` turns the
composed config into the two dataclasses, which validate every value.
"""
from __future__ import annotations

from hydra.core.config_store import ConfigStore

from torchrl_r2.config import R2DreamerConfig
from torchrl_r2.training.config import recipe_defaults

__all__ = ["RECIPE", "register_recipe"]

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
