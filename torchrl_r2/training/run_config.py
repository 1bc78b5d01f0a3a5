"""Configuration of a training run, in the shape of the Hydra recipe.

:class:`RunConfig` holds one dataclass per recipe group (:mod:`~torchrl_r2.training.run_settings`)
and the run-wide settings at the top, as ``examples/configs/config.yaml`` does:
``cfg.env.task``, ``cfg.train.steps``, ``cfg.eval.every``, ``cfg.logger.backend``,
``cfg.checkpoint.keep``, ``cfg.seed``. The same path sets a value on the command line
(``train.steps=1000``) and names it in ``config.json`` and in every error message.

Run directories written by earlier layouts still load:
:func:`~torchrl_r2.training.saved_configs.upgrade_saved` maps them onto this one.
:func:`check_compatible` holds every rule that ties the method to the run.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import torch

from torchrl_r2.config import R2DreamerConfig
from torchrl_r2.methods import get_method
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
    "GROUPS",
    "LOGGER_BACKENDS",
    "RunConfig",
    "check_compatible",
    "check_device",
    "configs_from_dict",
    "recipe_defaults",
    "saved_config",
]

#: The recipe's groups and their dataclasses, in the order of ``RunConfig``.
GROUPS = {
    "env": RunEnvSettings,
    "train": TrainSettings,
    "eval": EvalSettings,
    "logger": LoggerSettings,
    "checkpoint": CheckpointSettings,
}


@dataclass
class RunConfig:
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
        >>> from torchrl_r2.training import RunEnvSettings, RunConfig, TrainSettings
        >>> config = RunConfig(env=RunEnvSettings(task="cartpole_swingup", num_envs=1),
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
    def from_tree(cls, tree: dict) -> RunConfig:
        """Build from a recipe-shaped dict (``{"env": {...}, "train": {...}, "seed": 0, ...}``).

        A missing entry keeps its default; an unknown one raises ``TypeError`` naming it.

        Examples:
            >>> RunConfig.from_tree({"env": {"task": "cartpole_balance"}, "seed": 3}).env.time_limit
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
    def from_overrides(cls, overrides: dict) -> RunConfig:
        """Build from recipe paths, as the command line gives them (``{"train.steps": 1000}``).

        Examples:
            >>> config = RunConfig.from_overrides({"env.task": "cartpole_balance", "train.steps": 1000})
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


def saved_config(model_config: R2DreamerConfig, config: RunConfig) -> dict:
    """The run's two configs as ``config.json`` and checkpoints hold them: the recipe's tree, as JSON data.

    ``"model"``, then ``config``'s groups and top-level settings (tuples become lists).

    Examples:
        >>> tree = saved_config(R2DreamerConfig(size="tiny"), RunConfig())
        >>> tree["model"]["size"], tree["train"]["steps"], tree["env"]["task"], tree["seed"]
        ('tiny', 1010000, 'walker_walk', 0)
    """
    tree = {"model": dataclasses.asdict(model_config), **dataclasses.asdict(config)}
    return json.loads(json.dumps(tree, default=str))


def check_compatible(model: R2DreamerConfig, train: RunConfig) -> None:
    """Every rule that ties the representation method to the run; raise one error naming the settings.

    - A pixels-only method (DreamerPro) needs ``env.from_pixels=True``.
    - A method that augments its own inputs (DreamerPro) refuses ``train.random_shift``.

    The method itself is checked by the config (a registered name, settings of its
    class); ``train.random_shift`` against the observations by :class:`RunConfig`.

    Examples:
        >>> from torchrl_r2 import R2DreamerConfig
        >>> from torchrl_r2.training import RunEnvSettings
        >>> run = RunConfig(env=RunEnvSettings(task="cartpole_balance", from_pixels=False))
        >>> check_compatible(R2DreamerConfig(method="dreamerpro"), run)  # doctest: +NORMALIZE_WHITESPACE
        Traceback (most recent call last):
        ...
        ValueError: model.method='dreamerpro' (DreamerPro) augments images and needs pixel observations; got
            env.from_pixels=False.
    """
    method = get_method(model.method.name)
    if method.pixels_only and not train.env.from_pixels:
        raise ValueError(
            f"model.method={method.name!r} ({method.title}) augments images and needs pixel observations; "
            f"got env.from_pixels={train.env.from_pixels}."
        )
    if method.augments_itself and train.train.random_shift:
        raise ValueError(
            f"train.random_shift={train.train.random_shift} with model.method={method.name!r}: {method.title} "
            "already augments its own inputs; set train.random_shift=0."
        )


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
    """The grouped defaults of the Hydra recipe: ``model`` (``R2DreamerConfig``), then ``RunConfig``'s groups.

    Every value comes from the dataclasses' defaults (``run_dir`` starts at
    ``None``: Hydra's output directory; ``env.action_repeat`` and ``env.time_limit``
    at ``None``: the suite's). :func:`torchrl_r2.training.recipe.register_recipe`
    stores this tree as the recipe's schema.

    Examples:
        >>> tree = recipe_defaults()
        >>> tree["train"]["steps"], tree["eval"]["every"], tree["model"]["method"]["name"]
        (1010000, 10000, 'r2dreamer')
    """
    tree: dict = {"model": dataclasses.asdict(R2DreamerConfig())}
    for name, group in GROUPS.items():
        tree[name] = {item.name: item.default for item in dataclasses.fields(group)}
    for item in dataclasses.fields(RunConfig):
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
        ``(R2DreamerConfig, RunConfig)``, both validated, and compatible
        (:func:`check_compatible`).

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
        tree["run_dir"] = run_dir or RunConfig.run_dir
    model, train = R2DreamerConfig(**(cfg.get("model") or {})), RunConfig.from_tree(tree)
    check_compatible(model, train)
    return model, train
