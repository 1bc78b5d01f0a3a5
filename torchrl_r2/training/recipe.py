"""The Hydra recipe: its schema, registered from the dataclasses (one source for every default), and its job.

:func:`register_recipe` stores the tree of :func:`~torchrl_r2.training.run_config.recipe_defaults`
in Hydra's ``ConfigStore``: ``model`` is :class:`~torchrl_r2.R2DreamerConfig` itself
(a structured config; the method is the group ``model/method``, one option per registered
method: ``model/method=dreamerpro model.method.shift=2``), the
other groups are the fields of :class:`~torchrl_r2.training.RunConfig` where their
metadata places them (``env.task``, ``train.steps``, ``eval.every``, ``seed``). The
YAML files of ``examples/configs/`` only compose it and state differences: the
suite (``env=dmc|metaworld``) and presets. Hydra refuses an override of a name the
schema lacks, and :func:`~torchrl_r2.training.run_config.configs_from_dict` turns the
composed config into the two dataclasses, which validate every value. Each job of the
recipe then runs :func:`train_or_resume`.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Sequence
from pathlib import Path

from hydra.core.config_store import ConfigStore
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import MISSING, OmegaConf

from torchrl_r2.config import R2DreamerConfig, import_method_modules
from torchrl_r2.methods import METHODS
from torchrl_r2.training.autoresume import AUTO, finished_summary, resolve_auto_resume
from torchrl_r2.training.run_config import RunConfig, recipe_defaults
from torchrl_r2.training.trainer import Trainer

__all__ = ["METHOD_GROUP", "RECIPE", "method_modules_in", "register_recipe", "train_or_resume"]

log = logging.getLogger(__name__)

#: The name the recipe's YAML puts first in its defaults list.
RECIPE = "recipe"
#: The config group of the representation method: one option per registered method.
METHOD_GROUP = "model/method"


def register_recipe(name: str = RECIPE, method_modules: Sequence[str] = ()) -> None:
    """Store the recipe's schema and its method group in Hydra's ``ConfigStore`` (call before ``hydra.main`` runs).

    Args:
        name (str, optional): The schema's name. Defaults to :data:`RECIPE`.
        method_modules (sequence of str, optional): Modules to import first, which
            register methods from outside the package (:func:`method_modules_in`).
            Defaults to ``()``.

    Examples:
        >>> from hydra.core.config_store import ConfigStore
        >>> register_recipe()
        >>> node = ConfigStore.instance().load("recipe.yaml").node
        >>> node.defaults, node.train.steps, node.run_dir
        (['_self_', {'model/method': 'r2dreamer'}], 1010000, None)
        >>> ConfigStore.instance().load("model/method/dreamerpro.yaml").node.num_prototypes
        2500
    """
    import_method_modules(tuple(method_modules))
    store = ConfigStore.instance()
    for method in METHODS.values():  # typed: Hydra checks model.method.* overrides against each
        store.store(group=METHOD_GROUP, name=method.name, node=method.settings)
    tree = recipe_defaults()
    model = OmegaConf.structured(R2DreamerConfig)  # typed: Hydra checks model.* overrides against it
    model.method = MISSING  # the group's option fills it in (a node of the default's type would refuse the others)
    default = next(f for f in dataclasses.fields(R2DreamerConfig) if f.name == "method").default_factory()
    tree["model"] = model
    store.store(name=name, node={"defaults": ["_self_", {METHOD_GROUP: default.name}], **tree})


def method_modules_in(overrides: Sequence[str]) -> tuple[str, ...]:
    """The modules that ``model.method_modules=[...]`` names among Hydra command-line overrides.

    Examples:
        >>> method_modules_in(["env.task=walker_walk", "model.method_modules=[my_methods.cosine]"])
        ('my_methods.cosine',)
        >>> method_modules_in(["-m", "seed=0,1"])
        ()
    """
    found: tuple[str, ...] = ()
    candidates = [item for item in overrides if item.lstrip("+~").startswith("model.method_modules=")]
    for override in OverridesParser.create().parse_overrides(candidates):
        value = override.value()
        found = tuple(value) if isinstance(value, list) else (value,)
    return found


def train_or_resume(model_config: R2DreamerConfig, config: RunConfig) -> dict:
    """Run a :class:`~torchrl_r2.training.Trainer`, or with ``resume="auto"`` skip a finished run.

    The recipe (``examples/r2dreamer_dmc.py``) calls it for each of its jobs, so a rerun
    sweep skips its finished runs and continues the others (see the module's docstring).

    Args:
        model_config (R2DreamerConfig): The learner's settings.
        config (RunConfig): The run's settings; ``resume="auto"`` applies the rule of
            :func:`~torchrl_r2.training.autoresume.run_state`, any other value is passed
            to the Trainer as it is.

    Returns:
        The run's summary (:meth:`~torchrl_r2.training.Trainer.run`); for a skipped
        finished run, the ``summary.json`` it wrote then.

    Examples:
        Training needs an env, so this is a sketch::

            config = RunConfig(env=RunEnvSettings(task="cartpole_balance"), run_dir="sweeps/demo/run0",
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
