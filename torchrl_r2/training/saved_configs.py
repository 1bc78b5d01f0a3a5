"""Readers of the ``config.json`` layouts that earlier versions wrote: every run directory loads as today's configs.

:func:`upgrade_saved` maps a saved run config (``config.json``, a checkpoint's
``"config"``) onto today's layout, whatever version wrote it:

- the run settings of runs written before the grouped layout sat flat under
  ``"train"`` (``frames``, ``eval_every``, ...): they move to their recipe paths
  (:data:`FLAT_NAMES`);
- the model config (:func:`upgrade_saved_model`): the methods' flat fields of the oldest
  runs (``lambda_barlow``, ``dreamer_pro_shift``, ...), the training-maths options a
  config saved before them ran without (TorchRL's maths), ``rep_loss`` with every
  method's nested settings (today ``method``, the selected method's settings alone), and
  the shared weights ``lambda_reward``, ..., ``replay_value_weight`` (today the rows of
  ``loss_weights``).

Today's layout comes back as it is. Nothing here writes a file.
"""

from __future__ import annotations

import dataclasses

from torchrl_r2.settings import WorldModelWeights
from torchrl_r2.training.run_config import GROUPS, RunConfig
from torchrl_r2.training.run_settings import TrainSettings

__all__ = ["FLAT_NAMES", "upgrade_saved", "upgrade_saved_model"]

#: The eight settings whose flat name was not their name in the recipe group.
_RENAMED = {
    "train.steps": "frames",
    "env.backend": "env_backend",
    "eval.every": "eval_every",
    "eval.episodes": "eval_episodes",
    "eval.background": "eval_background",
    "checkpoint.every": "checkpoint_every",
    "checkpoint.keep": "keep_checkpoints",
    "logger.backend": "logger",
}
#: Settings added after the grouped layout: no old ``config.json`` holds them, so they have no flat name.
_NEWER_THAN_FLAT = frozenset({"env.shadow_size", "eval.random_episodes"})


def _flat_names() -> dict[str, str]:
    names = {}
    for group, cls in GROUPS.items():
        for item in dataclasses.fields(cls):
            path = f"{group}.{item.name}"
            if path not in _NEWER_THAN_FLAT:
                names[_RENAMED.get(path, item.name)] = path
    for item in dataclasses.fields(RunConfig):
        if item.name not in GROUPS:
            names[item.name] = item.name
    return names


#: The flat field names of ``RunConfig`` before the grouped layout -> their recipe path
#: (``"frames": "train.steps"``); how :func:`upgrade_saved` reads an old ``config.json``.
FLAT_NAMES: dict[str, str] = _flat_names()

#: The training maths of a model config saved before these four options existed (TorchRL's):
#: a saved config without a field ran with this value, and its optimiser state is TorchRL's.
_BEFORE_MATHS_OPTIONS = {
    "straight_through": "probs",
    "kl_unimix": 0.01,
    "discount_first_step": False,
    "optimizer": "torchrl",
}
#: Where the flat fields of a model config saved before the methods' nested settings went:
#: ``saved name -> (nested settings, its field)``.
_FLAT_METHOD_SETTINGS = {
    "lambda_barlow": ("barlow_twins", "lambda_barlow"),
    "redundancy_weight": ("barlow_twins", "redundancy_weight"),
    "barlow_eps": ("barlow_twins", "eps"),
    "lambda_reconstruction": ("reconstruction", "lambda_reconstruction"),
    "lambda_infonce": ("infonce", "lambda_infonce"),
    "lambda_swav": ("dreamer_pro", "lambda_swav"),
    "lambda_temporal": ("dreamer_pro", "lambda_temporal"),
    "lambda_norm": ("dreamer_pro", "lambda_norm"),
    "num_prototypes": ("dreamer_pro", "num_prototypes"),
    "prototype_dim": ("dreamer_pro", "prototype_dim"),
    "prototype_temperature": ("dreamer_pro", "temperature"),
    "sinkhorn_eps": ("dreamer_pro", "sinkhorn_eps"),
    "sinkhorn_iterations": ("dreamer_pro", "sinkhorn_iterations"),
    "freeze_prototypes_updates": ("dreamer_pro", "freeze_prototypes_updates"),
    "target_encoder_tau": ("dreamer_pro", "target_encoder_tau"),
    "dreamer_pro_shift": ("dreamer_pro", "shift"),
    "prototype_warm_up": ("dreamer_pro", "warm_up"),
}
#: ``rep_loss`` -> the model field that held its settings (every method's settings were saved).
_NESTED_SETTINGS = {
    "r2dreamer": "barlow_twins",
    "dreamer": "reconstruction",
    "infonce": "infonce",
    "dreamerpro": "dreamer_pro",
}
#: The model fields that were the shared loss weights -> their row of ``loss_weights``.
_WEIGHT_FIELDS = {
    **{name: entry for name, entry in WorldModelWeights.COEFFICIENTS.items()},
    "replay_value_weight": "loss_replay_value",
}


def upgrade_saved_model(model: dict) -> dict:
    """A saved model config in today's layout (see the module docstring); today's comes back equal.

    Examples:
        >>> old = {"size": "tiny", "rep_loss": "dreamer", "lambda_reward": 0.5, "straight_through": "gumbel",
        ...        "kl_unimix": 0.0, "discount_first_step": True, "optimizer": "laprop",
        ...        "barlow_twins": {"lambda_barlow": 0.05}, "reconstruction": {"lambda_reconstruction": 2.0}}
        >>> new = upgrade_saved_model(old)
        >>> new["method"], new["loss_weights"]
        ({'name': 'dreamer', 'lambda_reconstruction': 2.0}, {'loss_model_reward': 0.5})
        >>> upgrade_saved_model({"size": "tiny", "lambda_barlow": 0.1})["method"]
        {'name': 'r2dreamer', 'lambda_barlow': 0.1}
        >>> upgrade_saved_model(new) == new
        True
    """
    if isinstance(model.get("method"), dict):  # today's layout
        return dict(model)
    nested: dict = {}
    for name, value in {**_BEFORE_MATHS_OPTIONS, **model}.items():
        if name in _FLAT_METHOD_SETTINGS:
            settings, field = _FLAT_METHOD_SETTINGS[name]
            nested.setdefault(settings, {})[field] = value
        elif name in _WEIGHT_FIELDS:
            nested.setdefault("loss_weights", {})[_WEIGHT_FIELDS[name]] = value
        elif isinstance(value, dict):
            nested.setdefault(name, {}).update(value)
        else:
            nested[name] = value
    method = nested.pop("rep_loss", "r2dreamer")
    settings = {name: nested.pop(name, {}) for name in _NESTED_SETTINGS.values()}.get(_NESTED_SETTINGS.get(method), {})
    nested["method"] = {"name": method, **settings}
    return nested


def upgrade_saved(saved: dict) -> dict:
    """A saved run config (``config.json``, a checkpoint's ``"config"``) in today's layout.

    An old run layout (``{"model": ..., "train": {"task", "frames", ...}}``, flat) is
    mapped through :data:`FLAT_NAMES`, an old model config through
    :func:`upgrade_saved_model`; today's layout comes back equal.

    Examples:
        >>> old = {"model": {"size": "tiny"}, "train": {"task": "hopper_hop", "frames": 500, "seed": 3}}
        >>> new = upgrade_saved(old)
        >>> new["env"]["task"], new["train"]["steps"], new["seed"], new["model"]["method"]
        ('hopper_hop', 500, 3, {'name': 'r2dreamer'})
    """
    tree = dict(saved)
    if "model" in tree:
        tree["model"] = upgrade_saved_model(tree["model"])
    train = tree.get("train") or {}
    if "env" in tree or set(train) <= {item.name for item in dataclasses.fields(TrainSettings)}:
        return tree
    grouped: dict = {key: value for key, value in tree.items() if key != "train"}
    unknown = sorted(set(train) - set(FLAT_NAMES))
    if unknown:
        raise TypeError(f"unknown flat RunConfig fields {unknown}; expected some of {sorted(FLAT_NAMES)}.")
    for name, value in train.items():
        *group, key = FLAT_NAMES[name].split(".")
        (grouped.setdefault(group[0], {}) if group else grouped)[key] = value
    return grouped
