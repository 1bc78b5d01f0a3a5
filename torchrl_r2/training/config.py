"""Configuration of a training run (env, replay, schedule, logging, checkpoints)."""
from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import torch

from torchrl_r2.cells import resolve_compile_mode
from torchrl_r2.training.collection_modes import COLLECTION_MODES  # the registered modes: sync, async, ...
from torchrl_r2.training.frames import EPISODE_STARTS
from torchrl_r2.training.replay import SLICES
from torchrl_r2.validation import check_fields, check_number

__all__ = [
    "TrainConfig",
    "COLLECTION_MODES",
    "ENV_BACKENDS",
    "LOGGER_BACKENDS",
    "check_device",
    "configs_from_dict",
    "recipe_defaults",
    "recipe_keys",
]

#: ``TrainConfig.logger`` values (TorchRL loggers); ``"none"`` logs to the console only.
LOGGER_BACKENDS = ("csv", "tensorboard", "wandb", "none")
#: ``TrainConfig.env_backend`` values: the training envs in this process (``SerialEnv``) or one worker process each
#: (``ParallelEnv``).
ENV_BACKENDS = ("serial", "parallel")

_UNCHANGED = object()


def _recipe(group: str | None, default, *, name: str | None = None, recipe_default=_UNCHANGED):
    """A ``TrainConfig`` field with its default and its place in the Hydra recipe.

    Args:
        group (str or None): The recipe group (``"eval"``); ``None`` for the top level.
        default: The field's default, the only place it is written.
        name (str, optional): The name inside the group when it differs from the
            field's (``eval.every`` sets ``eval_every``).
        recipe_default (optional): What the recipe starts from when it differs from
            ``default`` (``run_dir``: ``None``, Hydra's output directory).
    """
    metadata = {"recipe_group": group, "recipe_name": name}
    if recipe_default is not _UNCHANGED:
        metadata["recipe_default"] = recipe_default
    return field(default=default, metadata=metadata)


@dataclass
class TrainConfig:
    """Everything about a run except the learner's hyperparameters (see ``R2DreamerConfig``).

    Frames are **environment frames** (agent steps times ``action_repeat``), as in
    the paper. Each field also has its place in the Hydra recipe, given next to its
    default (:func:`recipe_keys`: ``env.task``, ``train.steps`` for ``frames``,
    ``eval.every`` for ``eval_every``, ``seed`` at the top, ...).

    Args:
        task (str): A task of one of :data:`~torchrl_r2.envs.SUITES`: DMC
            (``"walker_walk"``), DMC-Subtle (``"reacher_subtle"``), Meta-World MT1
            (``"assembly-v3"``) or Atari (``"atari_pong"``), see :func:`torchrl_r2.envs.make_env`. Defaults to
            ``"walker_walk"``.
        from_pixels (bool): 64x64 pixels (``True``) or proprio vectors. Defaults to ``True``.
        image_size (int): Defaults to ``64``.
        action_repeat (int, optional): Simulator frames per agent step. ``None`` (the
            default) takes the suite's own (``action_repeat`` of its
            :class:`~torchrl_r2.envs.Suite`).
        time_limit (int, optional): Episode length in frames. ``None`` (the default)
            takes the suite's own (``time_limit`` of its :class:`~torchrl_r2.envs.Suite`):
            the entry is the one place a suite's defaults are written.
        frames (int): Environment frames to train for. Defaults to ``1_010_000``.
        num_envs (int): Training envs stepped together. Defaults to ``16``.
        env_backend (str): How the training envs run, one of :data:`ENV_BACKENDS`
            (recipe ``env.backend``): ``"serial"``, one after the other in the
            collecting process (TorchRL ``SerialEnv``), or ``"parallel"``, one worker
            process each (``ParallelEnv``). A worker that dies (SIGKILL, a crash in
            the renderer) does not end the run: the batched env is rebuilt, the
            episodes it held end as truncated and ``env_faults`` counts the fault
            (:class:`~torchrl_r2.training.collection.TrainingCollection`). The
            evaluation envs stay serial. Defaults to ``"serial"``.
        steps_per_collect (int): Agent steps per env between two update phases.
            Defaults to ``4``.
        collection (str): One of :data:`COLLECTION_MODES` (recipe ``train.collection``).
            ``"sync"``: collect ``steps_per_collect`` steps per env, then train, in
            turn, in this process (bitwise reproducible). ``"async"``: a TorchRL
            ``AsyncCollector`` steps the envs in a process of its own with a copy of
            the policy, collecting the next batch while the learner trains on the
            frames stored so far. The train ratio still holds: the learner runs the
            updates the stored frames allow and then waits for the next batch when
            it is ahead; the collector, one batch ahead at most, waits for the
            learner to take its batch. Not reproducible bitwise (the policy weights
            reach the collector while it steps). Defaults to ``"sync"``.
        weight_sync_every (int): With ``collection="async"``, learner updates
            between two copies of the policy weights to the collector (TorchRL's
            weight sync, ``update_policy_weights_``). Defaults to ``16``.
        batch_size (int): Sequences per batch ``B``. Defaults to ``16``.
        batch_length (int): Steps per sequence ``T``. Defaults to ``64``.
        train_ratio (float): Replayed steps per policy step (``B*T`` per update).
            Defaults to ``512``.
        replay_capacity (int): Frames kept in replay (over all envs; an episode of
            ``n`` agent steps is ``n + 1`` frames). Defaults to ``500_000`` (the
            authors' code; the paper says 5e6).
        replay_memmap (bool): Memory-mapped replay storage in the run directory
            (large capacities). Defaults to ``False``.
        replay_device (str): Where replay lives: ``"cpu"`` (sampled slices go to
            a CUDA learner through pinned memory, without blocking) or the learner's
            CUDA device (``"cuda"``, as the authors keep it: no copy per update).
            Pixels stay uint8 until the encoder either way. Defaults to ``"cpu"``.
        random_shift (int): Maximum shift in pixels of a random-shift augmentation
            (:class:`~torchrl_r2.transforms.RandomShift`, one shift per sequence)
            applied to every replay batch before the update; ``0`` turns it off.
            The paper's "R2-Dreamer + DA" ablation sets it (preset ``r2dreamer_da``:
            3, as DreamerPro). Pixels only. Defaults to ``0``.
        latent_write_back (bool): After each update, write the training posterior
            back into the replay rows of the batch, so later slices start from a
            fresh latent (the authors' current code). ``False`` keeps the acting-time
            latent (their paper-era behaviour). Defaults to ``True``.
        slices (str): What a replay slice of ``batch_length + 1`` frames may span
            (:func:`~torchrl_r2.training.replay.make_replay_buffer`): ``"stream"``, an
            env's whole stream, across episode ends, with the RSSM restarting at each
            first frame (the authors'), or ``"episode"``, one episode (TorchRL's usual
            choice; episodes must then be at least ``batch_length + 1`` frames).
            Defaults to ``"stream"``.
        episode_starts (str): Where the learner's RSSM rollout restarts from zeros
            (:func:`~torchrl_r2.training.frames.learner_batch`): ``"encode"``, on the
            step into an episode's first frame, which is encoded, and its first action
            used, as the acting policy does (the authors'), or ``"torchrl"``, on the step
            out of it (TorchRL's transition convention: the first frame is not encoded
            and the first action is dropped; needs ``slices="episode"``).
            Defaults to ``"encode"``.
        eval_every (int): Frames between evaluations (also one at frame 0).
            Defaults to ``10_000``.
        eval_episodes (int): Evaluation episodes (separate envs, mode action).
            Defaults to ``10``.
        final_episodes (int): Episodes of the evaluation at the end of the run, on
            fresh envs seeded ``seed + 1_000_000 + i`` (the evaluation envs' seeds).
            It is the run's last point of ``eval.jsonl`` and ``curve.png``, and
            ``summary.json`` gives its mean, sample std (``ddof=1``) and standard
            error. Defaults to ``10``.
        random_baseline (bool): Also evaluate the uniform random policy (a seeded
            generator) on the final evaluation's env seeds, task, action repeat and
            episode length, on the state vector (no rendering: the same rewards and
            done flags). It goes to ``summary.json``, ``curve.png`` (a horizontal
            line) and the line ``final return A +- s (n) vs random B +- s (n)``.
            Defaults to ``False``.
        video_every (int): Write an eval video every this many evaluations
            (``0``: never). Defaults to ``5``.
        eval_background (bool): Run the periodic evaluations in their own process
            (:class:`~torchrl_r2.training.eval_process.EvalProcess`) on a copy of the
            weights, so that training does not stop for them; each keeps the frame
            count it was requested at, and gives the same returns as in the training
            process (the same weights, env seeds and random state). A checkpoint and
            the final evaluation (in the training process) wait for the pending ones.
            Defaults to ``False``.
        log_every (int): Frames between training-metric logs. Defaults to ``5_000``.
        checkpoint_every (int): Frames between checkpoints (and one at the end).
            Defaults to ``50_000``.
        keep_checkpoints (int): Checkpoints kept on disk. Defaults to ``2``.
        max_nonfinite_skips (int): Learner updates in a row skipped for a NaN/inf
            (in the batch, a loss or the gradient norm) after which the run stops
            with ``NonFiniteUpdateError``, keeping its last good checkpoint.
            Defaults to ``10``.
        logger (str): One of :data:`LOGGER_BACKENDS`. Defaults to ``"csv"``.
        wandb_mode (str): ``"offline"`` (no network) or ``"online"``. Defaults to
            ``"offline"``.
        run_dir (str): Output directory. Defaults to ``"runs/r2dreamer"``.
        resume (str): Run directory or checkpoint directory to resume from
            (``""``: start fresh), or ``"auto"``: this run's own ``run_dir``, resumed
            from its newest checkpoint when it has one, started fresh when not, and
            skipped when finished (``summary.json``) by
            :func:`~torchrl_r2.training.autoresume.train_or_resume` (what the recipe
            runs; the sweep presets set it). Defaults to ``""``.
        seed (int): Defaults to ``0``.
        device (str): Learner device. Defaults to ``"cpu"``.
        threads (int): torch intra-op threads (``0``: leave torch's default).
            Defaults to ``0``.
        compile (str): ``"off"`` (eager), ``"regional"`` (``torch.compile`` of the
            per-step cells: the RSSM posterior step and the imagination step, see
            :mod:`torchrl_r2.compile_cells`) or ``"full"`` (the whole update, compiled
            in a warm-up before the first update). The old bools are accepted:
            ``True`` is ``"full"``, ``False`` ``"off"``. Defaults to ``"off"``.
        mixed_precision (str or bool): Run the learner's forward pass under a bfloat16
            autocast, also on CPU (:class:`torchrl_r2.stepper.R2DreamerStepper`);
            distributions, KL and the Barlow Twins correlation stay fp32. ``"auto"``:
            only where the device computes bf16 natively (CUDA from compute capability
            8.0, a CPU with AVX512-BF16 or AMX), float32 elsewhere
            (:func:`torchrl_r2.precision.resolve_mixed_precision`); ``True`` forces it
            (with a warning where bf16 is emulated, 24-35x slower per matmul), ``False``
            runs float32. The run records the choice and why (``config.json``'s
            ``"resolved"``, ``summary.json``, the log). Defaults to ``"auto"``.
        retain_cpu_memory (bool): Keep freed CPU memory in the process's heap
            (:func:`torchrl_r2.cpu_memory.retain_freed_memory`): the learner's large
            temporaries are reused instead of page-faulting on every allocation (about
            20% less CPU time per tiny update here; the same values). Resident memory
            then stays at its peak. Linux with glibc only (elsewhere nothing changes).
            Defaults to ``True``.
        progress (bool): Show a tqdm progress bar. Defaults to ``True``.

    Examples:
        >>> from torchrl_r2.training import TrainConfig
        >>> config = TrainConfig(task="cartpole_swingup", num_envs=1)
        >>> config.updates_per_step  # 512 replayed steps per policy step, 16 x 64 per update
        0.5
    """

    task: str = _recipe("env", "walker_walk")
    from_pixels: bool = _recipe("env", True)
    image_size: int = _recipe("env", 64)
    action_repeat: int | None = _recipe("env", None)
    time_limit: int | None = _recipe("env", None)
    frames: int = _recipe("train", 1_010_000, name="steps")
    num_envs: int = _recipe("env", 16)
    env_backend: str = _recipe("env", "serial", name="backend")
    steps_per_collect: int = _recipe("train", 4)
    collection: str = _recipe("train", "sync")
    weight_sync_every: int = _recipe("train", 16)
    batch_size: int = _recipe("train", 16)
    batch_length: int = _recipe("train", 64)
    train_ratio: float = _recipe("train", 512.0)
    replay_capacity: int = _recipe("train", 500_000)
    replay_memmap: bool = _recipe("train", False)
    replay_device: str = _recipe("train", "cpu")
    random_shift: int = _recipe("train", 0)
    latent_write_back: bool = _recipe("train", True)
    slices: str = _recipe("train", "stream")
    episode_starts: str = _recipe("train", "encode")
    eval_every: int = _recipe("eval", 10_000, name="every")
    eval_episodes: int = _recipe("eval", 10, name="episodes")
    final_episodes: int = _recipe("eval", 10)
    random_baseline: bool = _recipe("eval", False)
    video_every: int = _recipe("eval", 5)
    eval_background: bool = _recipe("eval", False, name="background")
    log_every: int = _recipe("logger", 5_000)
    checkpoint_every: int = _recipe("checkpoint", 50_000, name="every")
    keep_checkpoints: int = _recipe("checkpoint", 2, name="keep")
    max_nonfinite_skips: int = _recipe("train", 10)
    logger: str = _recipe("logger", "csv", name="backend")
    wandb_mode: str = _recipe("logger", "offline")
    run_dir: str = _recipe(None, "runs/r2dreamer", recipe_default=None)
    resume: str = _recipe(None, "")
    seed: int = _recipe(None, 0)
    device: str = _recipe(None, "cpu")
    threads: int = _recipe(None, 0)
    compile: str = _recipe("train", "off")
    mixed_precision: bool | str = _recipe("train", "auto")
    retain_cpu_memory: bool = _recipe("train", True)
    progress: bool = _recipe(None, True)

    def __post_init__(self) -> None:
        if (self.time_limit is None or self.action_repeat is None) and isinstance(self.task, str):
            # The suite's defaults; an unknown task fails here, naming every suite's tasks.
            from torchrl_r2.envs import suite_of

            suite = suite_of(self.task)
            if self.time_limit is None:
                self.time_limit = suite.time_limit
            if self.action_repeat is None:
                self.action_repeat = suite.action_repeat
        if isinstance(self.compile, bool):  # the old setting: True compiled the whole update
            self.compile = resolve_compile_mode(self.compile, "train.compile")
        self.validate()

    def validate(self) -> None:
        """Raise one error naming the first bad field, before any heavy work.

        ``TypeError`` for a wrong type (an ``int`` field given ``2.5`` or ``"100"``),
        ``ValueError`` for a bad value (NaN and inf included). The task name is
        checked by the env factory, before any env is built, and the device's
        availability by the Trainer.
        """
        check_fields(self)
        positive = (
            "image_size", "action_repeat", "time_limit", "frames", "num_envs", "steps_per_collect",
            "batch_size", "eval_every", "eval_episodes", "final_episodes", "log_every", "checkpoint_every",
            "keep_checkpoints", "max_nonfinite_skips", "weight_sync_every",
        )
        for name in positive:
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}.")
        if self.batch_length < 2:
            raise ValueError(f"batch_length must be >= 2, got {self.batch_length}.")
        check_number("train_ratio", self.train_ratio, low=0, strict=True)
        if self.time_limit < self.action_repeat:
            raise ValueError(
                f"time_limit must be >= action_repeat ({self.action_repeat}) frames, got {self.time_limit}."
            )
        if not self.task:
            raise ValueError("task must name an environment, e.g. 'walker_walk'; got ''.")
        try:
            torch.device(self.device)
        except RuntimeError:
            raise ValueError(
                f"device={self.device!r} is not a torch device; use e.g. 'cpu', 'cuda' or 'cuda:0'."
            ) from None
        if self.video_every < 0 or self.threads < 0:
            raise ValueError("video_every and threads must be >= 0.")
        if self.random_shift < 0 or (self.random_shift and not self.from_pixels):
            raise ValueError(
                f"random_shift={self.random_shift} needs to be >= 0, and 0 without pixels "
                f"(from_pixels={self.from_pixels})."
            )
        if self.replay_capacity < self.num_envs * (self.batch_length + 1):
            raise ValueError(
                f"replay_capacity={self.replay_capacity} cannot hold one batch_length + 1 = "
                f"{self.batch_length + 1} step slice per env (num_envs={self.num_envs})."
            )
        resolve_compile_mode(self.compile, "train.compile")
        if not (isinstance(self.mixed_precision, bool) or self.mixed_precision == "auto"):
            raise ValueError(
                f"mixed_precision={self.mixed_precision!r} is unknown; choose 'auto' (bf16 where the device "
                "computes it natively), True or False."
            )
        self._validate_replay_slices()
        self._validate_replay_device()
        if self.env_backend not in ENV_BACKENDS:
            raise ValueError(f"env_backend={self.env_backend!r} is unknown; choose one of {ENV_BACKENDS}.")
        if self.collection not in COLLECTION_MODES:
            raise ValueError(f"collection={self.collection!r} is unknown; choose one of {COLLECTION_MODES}.")
        if self.logger not in LOGGER_BACKENDS:
            raise ValueError(f"logger={self.logger!r} is unknown; choose one of {LOGGER_BACKENDS}.")
        if self.wandb_mode not in ("offline", "online", "disabled"):
            raise ValueError(f"wandb_mode={self.wandb_mode!r}: choose offline, online or disabled.")

    def _validate_replay_device(self) -> None:
        try:
            replay, learner = torch.device(self.replay_device), torch.device(self.device)
        except RuntimeError:
            raise ValueError(f"replay_device={self.replay_device!r} is not a torch device; use 'cpu' or 'cuda'.") from None
        if replay.type not in ("cpu", learner.type):
            raise ValueError(
                f"replay_device={self.replay_device!r} with device={self.device!r}: replay lives on the CPU "
                "or on the learner's device."
            )
        if replay.type != "cpu" and self.replay_memmap:
            raise ValueError(
                f"replay_device={self.replay_device!r} with replay_memmap=True: a memory-mapped replay lives on "
                "disk; set replay_device='cpu' or replay_memmap=False."
            )

    def _validate_replay_slices(self) -> None:
        if self.slices not in SLICES:
            raise ValueError(f"slices={self.slices!r} is unknown; choose one of {tuple(SLICES)}.")
        if self.episode_starts not in EPISODE_STARTS:
            raise ValueError(
                f"episode_starts={self.episode_starts!r} is unknown; choose one of {EPISODE_STARTS}."
            )
        if self.episode_starts == "torchrl" and self.slices != "episode":
            raise ValueError(
                "episode_starts='torchrl' restarts the RSSM after an episode's first frame and cannot "
                "handle a slice that runs into the next episode; use it with slices='episode' "
                f"(got slices={self.slices!r})."
            )
        # An episode of n agent steps is n + 1 frames (its first frame, then one per step).
        frames_per_episode = math.ceil(self.time_limit / self.action_repeat) + 1
        if self.slices == "episode" and frames_per_episode < self.batch_length + 1:
            raise ValueError(
                f"slices='episode' needs episodes of at least batch_length + 1 = {self.batch_length + 1} "
                f"frames; time_limit={self.time_limit} at action_repeat={self.action_repeat} gives "
                f"{frames_per_episode}. Use slices='stream' or a longer time_limit."
            )

    @property
    def updates_per_step(self) -> float:
        """Learner updates per agent step: ``train_ratio / (B * T)``."""
        return self.train_ratio / (self.batch_size * self.batch_length)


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


def recipe_keys() -> dict[str, str]:
    """``TrainConfig`` field -> its dotted name in the Hydra recipe, from the fields' own metadata.

    Most names are the field's under its group (``env.task``); a few read better
    in their group (``train.steps`` sets ``frames``, ``eval.every`` ``eval_every``,
    ``logger.backend`` ``logger``); the run-wide ones sit at the top (``seed``).
    ``model.*`` are the fields of :class:`~torchrl_r2.R2DreamerConfig` as they are.

    Examples:
        >>> keys = recipe_keys()
        >>> keys["task"], keys["frames"], keys["eval_every"], keys["seed"]
        ('env.task', 'train.steps', 'eval.every', 'seed')
    """
    keys = {}
    for item in dataclasses.fields(TrainConfig):
        if "recipe_group" not in item.metadata:
            raise TypeError(
                f"TrainConfig.{item.name} has no place in the Hydra recipe; declare it with "
                "_recipe(group, default), e.g. _recipe(\"train\", 0)."
            )
        group, name = item.metadata["recipe_group"], item.metadata["recipe_name"] or item.name
        keys[item.name] = f"{group}.{name}" if group else name
    return keys


def recipe_defaults() -> dict:
    """The grouped defaults of the Hydra recipe: ``model`` (``R2DreamerConfig``), then the ``TrainConfig`` groups.

    Every value comes from the dataclasses' defaults (``run_dir`` starts at
    ``None``: Hydra's output directory). :func:`torchrl_r2.training.recipe.register_recipe`
    stores this tree as the recipe's schema.

    Examples:
        >>> tree = recipe_defaults()
        >>> tree["train"]["steps"], tree["eval"]["every"], tree["model"]["dreamer_pro"]["shift"]
        (1010000, 10000, 3)
    """
    from torchrl_r2.config import R2DreamerConfig

    tree: dict = {"model": dataclasses.asdict(R2DreamerConfig())}
    for item in dataclasses.fields(TrainConfig):
        *group, name = recipe_keys()[item.name].split(".")
        node = tree.setdefault(group[0], {}) if group else tree
        node[name] = item.metadata.get("recipe_default", item.default)
    return tree


def configs_from_dict(cfg: dict, *, run_dir: str | None = None):
    """Map the grouped config of the Hydra recipe (:func:`recipe_defaults`) onto the dataclasses.

    Args:
        cfg (dict): With groups ``env``, ``model``, ``train``, ``eval``, ``logger``,
            ``checkpoint`` and the top-level ``resume``, ``run_dir``, ``device``,
            ``seed``, ``threads``, ``progress`` (:func:`recipe_keys`); a missing entry
            keeps the dataclass default. Unknown entries raise ``TypeError`` naming them.
        run_dir (str, optional): Used when ``cfg["run_dir"]`` is empty.

    Returns:
        ``(R2DreamerConfig, TrainConfig)``, both validated.

    Examples:
        >>> from torchrl_r2.training.config import configs_from_dict
        >>> model, train = configs_from_dict({"model": {"size": "tiny"}, "train": {"steps": 1000}})
        >>> model.size, train.frames
        ('tiny', 1000)
    """
    from torchrl_r2.config import R2DreamerConfig

    fields_by_key = {key: name for name, key in recipe_keys().items()}
    groups = {key.split(".")[0] for key in fields_by_key if "." in key}
    unknown = set(cfg) - groups - set(fields_by_key) - {"model", "preset", "hydra"}
    if unknown:
        expected = sorted(groups | {"model"} | {key for key in fields_by_key if "." not in key})
        raise TypeError(f"unknown config entries {sorted(unknown)}; expected {expected}.")
    fields: dict = {}
    for key, value in cfg.items():
        if key in groups:
            for name, entry in dict(value or {}).items():
                if f"{key}.{name}" not in fields_by_key:
                    allowed = sorted(k.split(".", 1)[1] for k in fields_by_key if k.startswith(f"{key}."))
                    raise TypeError(f"unknown config entry {key}.{name}; expected {allowed}.")
                fields[fields_by_key[f"{key}.{name}"]] = entry
        elif key in fields_by_key and value is not None:
            fields[fields_by_key[key]] = value
    if not fields.get("run_dir") and fields.get("resume") and fields["resume"] != "auto":
        # Resuming continues in the run's own directory ("auto" is the run directory's own state).
        resume = Path(fields["resume"])
        fields["run_dir"] = str(resume.parent.parent if (resume / "state.pt").is_file() else resume)
    if not fields.get("run_dir"):
        fields["run_dir"] = run_dir or TrainConfig.run_dir
    model = R2DreamerConfig.from_recipe(cfg.get("model") or {})
    try:
        train = TrainConfig(**fields)
    except (TypeError, ValueError) as error:
        # The message names the dataclass field; say which recipe name sets it when they differ.
        renamed = [f"{name} is {key}" for name, key in recipe_keys().items()
                   if key.rsplit(".", 1)[-1] != name and re.search(rf"\b{name}\b", str(error))]
        if not renamed:
            raise
        raise type(error)(f"{error} (in the recipe, {', '.join(renamed)})") from None
    return model, train
