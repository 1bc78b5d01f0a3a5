"""Configuration of a training run, in the shape of the Hydra recipe.

:class:`TrainConfig` holds one dataclass per recipe group (:mod:`~torchrl_r2.training.run_settings`)
and the run-wide settings at the top, as ``examples/configs/config.yaml`` does:
``cfg.env.task``, ``cfg.train.steps``, ``cfg.eval.every``, ``cfg.logger.backend``,
``cfg.checkpoint.keep``, ``cfg.seed``. The same path sets a value on the command line
(``train.steps=1000``) and names it in ``config.json`` and in every error message.

Run directories written before this layout (a flat ``"train"`` entry: ``frames``,
``eval_every``, ...) still load: :func:`upgrade_saved` maps them through
:data:`FLAT_NAMES`.
"""
from __future__ import annotations

import dataclasses
import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import torch

from torchrl_r2.config import R2DreamerConfig
from torchrl_r2.training.run_settings import (
    COLLECTION_MODES,
    ENV_BACKENDS,
    LOGGER_BACKENDS,
    CheckpointSettings,
    EvalSettings,
    LoggerSettings,
    RunEnvSettings,
    TrainSettings,
    check_settings,
    setting,
)

__all__ = [
    "COLLECTION_MODES",
    "ENV_BACKENDS",
    "FLAT_NAMES",
    "GROUPS",
    "LOGGER_BACKENDS",
    "TrainConfig",
    "check_device",
    "configs_from_dict",
    "recipe_defaults",
    "recipe_keys",
    "saved_config",
    "upgrade_saved",
]

#: The recipe's groups and their dataclasses, in the order of ``TrainConfig``.
GROUPS = {
    "env": RunEnvSettings,
    "train": TrainSettings,
    "eval": EvalSettings,
    "logger": LoggerSettings,
    "checkpoint": CheckpointSettings,
}


@dataclass
class TrainConfig:
    """Everything about a run except the learner's hyperparameters (see ``R2DreamerConfig``).

    One dataclass per group of the Hydra recipe, then the run-wide settings, so that
    a path reads the same in Python, on the command line and in ``config.json``
    (``cfg.train.batch_length`` is ``train.batch_length``). Each group documents its
    fields: :class:`~torchrl_r2.training.run_settings.RunEnvSettings`,
    :class:`~torchrl_r2.training.run_settings.TrainSettings`,
    :class:`~torchrl_r2.training.run_settings.EvalSettings`,
    :class:`~torchrl_r2.training.run_settings.LoggerSettings`,
    :class:`~torchrl_r2.training.run_settings.CheckpointSettings`.

    Args:
        env (RunEnvSettings): The task and its envs (``env.*``).
        train (TrainSettings): Collection, replay and the learner's schedule (``train.*``).
        eval (EvalSettings): Evaluations (``eval.*``).
        logger (LoggerSettings): Training metrics (``logger.*``).
        checkpoint (CheckpointSettings): Checkpoints (``checkpoint.*``).
        run_dir (str): Output directory. Defaults to ``"runs/r2dreamer"`` (the recipe:
            Hydra's output directory).
        resume (str): Run directory or checkpoint directory to resume from (``""``:
            start fresh), or ``"auto"``: this run's own ``run_dir``, resumed from its
            newest checkpoint when it has one, started fresh when not, and skipped when
            finished (``summary.json``) by :func:`~torchrl_r2.training.recipe.train_or_resume`
            (what the recipe runs; the sweep presets set it). Defaults to ``""``.
        seed (int): Defaults to ``0``.
        device (str): Learner device. Defaults to ``"cpu"``.
        threads (int): torch intra-op threads (``0``: leave torch's default). Defaults to ``0``.
        progress (bool): Show a tqdm progress bar. Defaults to ``True``.

    Examples:
        >>> from torchrl_r2.training import RunEnvSettings, TrainConfig, TrainSettings
        >>> config = TrainConfig(env=RunEnvSettings(task="cartpole_swingup", num_envs=1),
        ...                      train=TrainSettings(steps=10_000))
        >>> config.env.action_repeat, config.train.steps, config.train.updates_per_step
        (2, 10000, 0.5)
    """

    env: RunEnvSettings = field(default_factory=RunEnvSettings)
    train: TrainSettings = field(default_factory=TrainSettings)
    eval: EvalSettings = field(default_factory=EvalSettings)
    logger: LoggerSettings = field(default_factory=LoggerSettings)
    checkpoint: CheckpointSettings = field(default_factory=CheckpointSettings)
    run_dir: str = field(default="runs/r2dreamer", metadata={"recipe_default": None})
    resume: str = setting("")
    seed: int = setting(0)
    device: str = setting("cpu")
    threads: int = setting(0, min=0)
    progress: bool = setting(True)

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise one error naming the first bad setting by its recipe path, before any heavy work.

        ``TypeError`` for a wrong type (an ``int`` setting given ``2.5`` or ``"100"``),
        ``ValueError`` for a bad value (NaN and inf included). The task name is
        checked by the env factory, before any env is built, and the device's
        availability by the Trainer.
        """
        for name, cls in GROUPS.items():
            group = getattr(self, name)
            if not isinstance(group, cls):
                raise TypeError(f"{name} must be a {cls.__name__}, got {group!r}.")
            group.validate()
        check_settings(self, "")
        try:
            torch.device(self.device)
        except RuntimeError:
            raise ValueError(
                f"device={self.device!r} is not a torch device; use e.g. 'cpu', 'cuda' or 'cuda:0'."
            ) from None
        env, train = self.env, self.train
        if train.random_shift and not env.from_pixels:
            raise ValueError(
                f"train.random_shift={train.random_shift} needs pixels; set it to 0 with "
                f"env.from_pixels={env.from_pixels}."
            )
        if train.replay_capacity < env.num_envs * (train.batch_length + 1):
            raise ValueError(
                f"train.replay_capacity={train.replay_capacity} cannot hold one train.batch_length + 1 = "
                f"{train.batch_length + 1} step slice per env (env.num_envs={env.num_envs})."
            )
        self._validate_replay_device()
        # An episode of n agent steps is n + 1 frames (its first frame, then one per step).
        frames_per_episode = math.ceil(env.time_limit / env.action_repeat) + 1
        if train.slices == "episode" and frames_per_episode < train.batch_length + 1:
            raise ValueError(
                f"train.slices='episode' needs episodes of at least train.batch_length + 1 = "
                f"{train.batch_length + 1} frames; env.time_limit={env.time_limit} at env.action_repeat="
                f"{env.action_repeat} gives {frames_per_episode}. Use train.slices='stream' or a longer "
                "env.time_limit."
            )

    def _validate_replay_device(self) -> None:
        train = self.train
        try:
            replay, learner = torch.device(train.replay_device), torch.device(self.device)
        except RuntimeError:
            raise ValueError(
                f"train.replay_device={train.replay_device!r} is not a torch device; use 'cpu' or 'cuda'."
            ) from None
        if replay.type not in ("cpu", learner.type):
            raise ValueError(
                f"train.replay_device={train.replay_device!r} with device={self.device!r}: replay lives on the "
                "CPU or on the learner's device."
            )
        if replay.type != "cpu" and train.replay_memmap:
            raise ValueError(
                f"train.replay_device={train.replay_device!r} with train.replay_memmap=True: a memory-mapped "
                "replay lives on disk; set train.replay_device='cpu' or train.replay_memmap=False."
            )

    @classmethod
    def from_tree(cls, tree: dict) -> TrainConfig:
        """Build from a recipe-shaped dict (``{"env": {...}, "train": {...}, "seed": 0, ...}``).

        A missing entry keeps its default; an unknown one raises ``TypeError`` naming it.

        Examples:
            >>> TrainConfig.from_tree({"env": {"task": "cartpole_balance"}, "seed": 3}).env.time_limit
            1000
        """
        top = {item.name for item in dataclasses.fields(cls)} - set(GROUPS)
        unknown = set(tree) - top - set(GROUPS)
        if unknown:
            raise TypeError(f"unknown config entries {sorted(unknown)}; expected {sorted(top | set(GROUPS))}.")
        kwargs = {key: value for key, value in tree.items() if key in top and value is not None}
        for name, group in GROUPS.items():
            entries = dict(tree.get(name) or {})
            allowed = [item.name for item in dataclasses.fields(group)]
            for key in entries:
                if key not in allowed:
                    raise TypeError(f"unknown config entry {name}.{key}; expected {sorted(allowed)}.")
            kwargs[name] = group(**entries)
        return cls(**kwargs)

    @classmethod
    def from_overrides(cls, overrides: dict) -> TrainConfig:
        """Build from recipe paths, as the command line gives them (``{"train.steps": 1000}``).

        Examples:
            >>> config = TrainConfig.from_overrides({"env.task": "cartpole_balance", "train.steps": 1000})
            >>> config.env.task, config.train.steps, config.eval.every
            ('cartpole_balance', 1000, 10000)
        """
        tree: dict = {}
        for path, value in overrides.items():
            *group, key = path.split(".")
            if len(group) > 1:
                raise TypeError(f"unknown config entry {path}; a path is <group>.<setting> or <setting>.")
            (tree.setdefault(group[0], {}) if group else tree)[key] = value
        return cls.from_tree(tree)

    @classmethod
    def from_flat(cls, **flat) -> TrainConfig:
        """Deprecated: build from the flat names of torchrl-r2 before the grouped layout.

        ``frames`` is ``train.steps``, ``eval_every`` ``eval.every`` and so on
        (:data:`FLAT_NAMES`). It warns, and goes in the next release: write
        ``TrainConfig(train=TrainSettings(steps=...))`` or :meth:`from_tree`.

        Examples:
            >>> import warnings
            >>> with warnings.catch_warnings():
            ...     warnings.simplefilter("ignore", DeprecationWarning)
            ...     TrainConfig.from_flat(task="cartpole_balance", frames=1000).train.steps
            1000
        """
        warnings.warn(
            "TrainConfig.from_flat is deprecated: build TrainConfig(env=RunEnvSettings(...), "
            "train=TrainSettings(...), ...) or TrainConfig.from_tree({...}).",
            DeprecationWarning,
            stacklevel=2,
        )
        return cls.from_overrides(_paths_from_flat(flat))


#: The eight settings whose flat name was not their name in the recipe group.
_RENAMED = {
    "train.steps": "frames", "env.backend": "env_backend", "eval.every": "eval_every",
    "eval.episodes": "eval_episodes", "eval.background": "eval_background",
    "checkpoint.every": "checkpoint_every", "checkpoint.keep": "keep_checkpoints", "logger.backend": "logger",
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
    for item in dataclasses.fields(TrainConfig):
        if item.name not in GROUPS:
            names[item.name] = item.name
    return names


#: The flat field names of ``TrainConfig`` before the grouped layout -> their recipe path
#: (``"frames": "train.steps"``); how :func:`upgrade_saved` reads an old ``config.json``.
FLAT_NAMES: dict[str, str] = _flat_names()


def _paths_from_flat(flat: dict) -> dict:
    unknown = sorted(set(flat) - set(FLAT_NAMES))
    if unknown:
        raise TypeError(f"unknown flat TrainConfig fields {unknown}; expected some of {sorted(FLAT_NAMES)}.")
    return {FLAT_NAMES[name]: value for name, value in flat.items()}


def saved_config(model_config: R2DreamerConfig, config: TrainConfig) -> dict:
    """The run's two configs as ``config.json`` and checkpoints hold them: the recipe's tree, as JSON data.

    ``"model"``, then ``config``'s groups and top-level settings (tuples become lists).

    Examples:
        >>> tree = saved_config(R2DreamerConfig(size="tiny"), TrainConfig())
        >>> tree["model"]["size"], tree["train"]["steps"], tree["env"]["task"], tree["seed"]
        ('tiny', 1010000, 'walker_walk', 0)
    """
    tree = {"model": dataclasses.asdict(model_config), **dataclasses.asdict(config)}
    return json.loads(json.dumps(tree, default=str))


def upgrade_saved(saved: dict) -> dict:
    """A saved run config (``config.json``, a checkpoint's ``"config"``) in the grouped layout.

    An old layout (``{"model": ..., "train": {"task", "frames", ...}}``, flat) is mapped
    through :data:`FLAT_NAMES`; the grouped layout comes back as it is.

    Examples:
        >>> old = {"model": {"size": "tiny"}, "train": {"task": "hopper_hop", "frames": 500, "seed": 3}}
        >>> new = upgrade_saved(old)
        >>> new["env"]["task"], new["train"]["steps"], new["seed"], new["model"]
        ('hopper_hop', 500, 3, {'size': 'tiny'})
    """
    train = saved.get("train") or {}
    if "env" in saved or set(train) <= {item.name for item in dataclasses.fields(TrainSettings)}:
        return saved
    tree: dict = {key: value for key, value in saved.items() if key != "train"}
    for path, value in _paths_from_flat(train).items():
        *group, key = path.split(".")
        (tree.setdefault(group[0], {}) if group else tree)[key] = value
    return tree


def recipe_keys() -> dict[str, str]:
    """Deprecated: the flat ``TrainConfig`` field names of before -> their recipe path (:data:`FLAT_NAMES`).

    The fields now carry their recipe path (``cfg.train.steps``); this mapping only
    translates old names, and goes in the next release.

    Examples:
        >>> import warnings
        >>> with warnings.catch_warnings():
        ...     warnings.simplefilter("ignore", DeprecationWarning)
        ...     recipe_keys()["frames"]
        'train.steps'
    """
    warnings.warn("recipe_keys is deprecated: TrainConfig's fields are their recipe paths; see FLAT_NAMES.",
                  DeprecationWarning, stacklevel=2)
    return dict(FLAT_NAMES)


def check_device(device: str) -> None:
    """Raise ``ValueError`` if ``device`` is not usable on this machine (before any heavy work).

    Examples:
        >>> check_device("cpu")
    """
    target = torch.device(device)
    if target.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count == 0 or (target.index or 0) >= count:
            raise ValueError(f"device={device!r}, but this machine has {count} CUDA device(s).")


def recipe_defaults() -> dict:
    """The grouped defaults of the Hydra recipe: ``model`` (``R2DreamerConfig``), then ``TrainConfig``'s groups.

    Every value comes from the dataclasses' defaults (``run_dir`` starts at
    ``None``: Hydra's output directory; ``env.action_repeat`` and ``env.time_limit``
    at ``None``: the suite's). :func:`torchrl_r2.training.recipe.register_recipe`
    stores this tree as the recipe's schema.

    Examples:
        >>> tree = recipe_defaults()
        >>> tree["train"]["steps"], tree["eval"]["every"], tree["model"]["dreamer_pro"]["shift"]
        (1010000, 10000, 3)
    """
    tree: dict = {"model": dataclasses.asdict(R2DreamerConfig())}
    for name, group in GROUPS.items():
        tree[name] = {item.name: item.default for item in dataclasses.fields(group)}
    for item in dataclasses.fields(TrainConfig):
        if item.name not in GROUPS:
            tree[item.name] = item.metadata.get("recipe_default", item.default)
    return tree


def configs_from_dict(cfg: dict, *, run_dir: str | None = None):
    """Map the grouped config of the Hydra recipe (:func:`recipe_defaults`) onto the dataclasses.

    Args:
        cfg (dict): With groups ``env``, ``model``, ``train``, ``eval``, ``logger``,
            ``checkpoint`` and the top-level ``resume``, ``run_dir``, ``device``,
            ``seed``, ``threads``, ``progress``; a missing entry keeps the dataclass
            default. Unknown entries raise ``TypeError`` naming them.
        run_dir (str, optional): Used when ``cfg["run_dir"]`` is empty.

    Returns:
        ``(R2DreamerConfig, TrainConfig)``, both validated.

    Examples:
        >>> model, train = configs_from_dict({"model": {"size": "tiny"}, "train": {"steps": 1000}})
        >>> model.size, train.train.steps
        ('tiny', 1000)
    """
    tree = {key: value for key, value in cfg.items() if key not in ("model", "preset", "hydra")}
    resume = tree.get("resume")
    if not tree.get("run_dir") and resume and resume != "auto":
        # Resuming continues in the run's own directory ("auto" is the run directory's own state).
        path = Path(resume)
        tree["run_dir"] = str(path.parent.parent if (path / "state.pt").is_file() else path)
    if not tree.get("run_dir"):
        tree["run_dir"] = run_dir or TrainConfig.run_dir
    model = R2DreamerConfig.from_recipe(cfg.get("model") or {})
    return model, TrainConfig.from_tree(tree)
