"""The groups of a run's configuration, one dataclass per group of the Hydra recipe.

:class:`~torchrl_r2.training.run_config.RunConfig` holds one of each: ``cfg.env``,
``cfg.train``, ``cfg.eval``, ``cfg.logger`` and ``cfg.checkpoint``, so that
``cfg.train.batch_length`` in Python is ``train.batch_length`` on the command line and
in ``config.json``. Each field states its own bounds and choices next to its default
(:func:`setting`), and :func:`check_settings` reads them back: an error names the
setting by its recipe path.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import ClassVar

from torchrl_r2.cells import resolve_compile_mode
from torchrl_r2.envs import EnvSettings, suite_of
from torchrl_r2.training.collection_modes import COLLECTION_MODES  # the registered modes: sync, async, ...
from torchrl_r2.training.frames import EPISODE_STARTS
from torchrl_r2.training.replay import SLICES
from torchrl_r2.validation import check_fields, check_number

__all__ = [
    "COLLECTION_MODES",
    "ENV_BACKENDS",
    "LOGGER_BACKENDS",
    "CheckpointSettings",
    "EvalSettings",
    "LoggerSettings",
    "RunEnvSettings",
    "TrainSettings",
    "check_settings",
    "setting",
]

#: ``logger.backend`` values (TorchRL loggers); ``"none"`` logs to the console only.
LOGGER_BACKENDS = ("csv", "tensorboard", "wandb", "none")
#: ``env.backend`` values: the training envs in this process (``SerialEnv``) or one worker process each
#: (``ParallelEnv``).
ENV_BACKENDS = ("serial", "parallel")


def setting(default, *, min: int | None = None, above: float | None = None, choices: tuple | None = None):
    """A settings field with its default and the facts :func:`check_settings` checks.

    Args:
        default: The field's default, the only place it is written.
        min (int, optional): The smallest value allowed (``None`` values pass: a
            suite's default is filled in later).
        above (float, optional): The value must be strictly greater (NaN and inf refused).
        choices (tuple, optional): The values allowed.

    Examples:
        >>> setting(4, min=1).metadata["min"]
        1
    """
    facts = {"min": min, "above": above, "choices": choices}
    return field(default=default, metadata={key: value for key, value in facts.items() if value is not None})


def check_settings(settings, path: str) -> None:
    """Check ``settings`` (a dataclass of :func:`setting` fields): types, then bounds and choices.

    Args:
        settings: A settings dataclass.
        path (str): Its place in the recipe (``"train"``; ``""`` for the top level),
            which every error message puts before the field's name.

    Raises:
        TypeError: a value of the wrong type.
        ValueError: a value out of bounds or not among the choices.

    Examples:
        >>> check_settings(TrainSettings(batch_length=1), "train")
        Traceback (most recent call last):
        ...
        ValueError: train.batch_length must be >= 2, got 1.
    """
    check_fields(settings, prefix=path)
    for item in dataclasses.fields(settings):
        value, facts = getattr(settings, item.name), item.metadata
        name = f"{path}.{item.name}" if path else item.name
        if facts.get("min") is not None and value is not None and not value >= facts["min"]:
            raise ValueError(f"{name} must be >= {facts['min']}, got {value}.")
        if facts.get("above") is not None:
            check_number(name, value, low=facts["above"], strict=True)
        if facts.get("choices") is not None and value not in facts["choices"]:
            raise ValueError(f"{name}={value!r} is unknown; choose one of {facts['choices']}.")


class _Group:
    """A group of the recipe: checked on construction, errors named ``<path>.<field>``."""

    path: ClassVar[str] = ""

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise one error naming the first bad setting by its recipe path."""
        check_settings(self, self.path)


@dataclass
class RunEnvSettings(_Group):
    """The run's envs (recipe group ``env``): the task, how many envs and how they run, and how each is built.

    ``from_pixels``, ``image_size``, ``action_repeat``, ``time_limit`` and
    ``shadow_size`` are the fields of :class:`~torchrl_r2.envs.EnvSettings` that a run
    sets (their defaults are read from there); :meth:`env_fields` gives them, with the
    seed, to :func:`~torchrl_r2.envs.make_env`.

    Frames are **environment frames** (agent steps times ``action_repeat``), as in the paper.

    Args:
        task (str): A task of one of :data:`~torchrl_r2.envs.SUITES`: DMC
            (``"walker_walk"``), DMC-Subtle (``"reacher_subtle"``), Meta-World MT1
            (``"assembly-v3"``) or Atari (``"atari_pong"``), see :func:`torchrl_r2.envs.make_env`.
            An unknown task fails at once, naming every suite's tasks. Defaults to ``"walker_walk"``.
        from_pixels (bool): 64x64 pixels (``True``) or proprio vectors. Defaults to ``True``.
        image_size (int): Defaults to ``64``.
        action_repeat (int, optional): Simulator frames per agent step. ``None`` (the
            default) takes the suite's own (``action_repeat`` of its :class:`~torchrl_r2.envs.Suite`).
        time_limit (int, optional): Episode length in frames. ``None`` (the default)
            takes the suite's own (``time_limit`` of its :class:`~torchrl_r2.envs.Suite`):
            the entry is the one place a suite's defaults are written.
        num_envs (int): Training envs stepped together. Defaults to ``16``.
        backend (str): How the training envs run, one of :data:`ENV_BACKENDS`:
            ``"serial"``, one after the other in the collecting process (TorchRL
            ``SerialEnv``), or ``"parallel"``, one worker process each
            (``ParallelEnv``). A worker that dies (SIGKILL, a crash in the renderer)
            does not end the run: the batched env is rebuilt, the episodes it held end
            as truncated and ``env_faults`` counts the fault
            (:class:`~torchrl_r2.training.collection.TrainingCollection`). The
            evaluation envs stay serial. Defaults to ``"serial"``.
        shadow_size (int, optional): Side in texels of the MuJoCo shadow map that every
            env of the run (training and evaluation) renders with, for DMC, DMC-Subtle
            and Meta-World (:class:`~torchrl_r2.envs.EnvSettings`). ``None`` (the
            default) keeps the task model's, so the frames are the suite's own.
            ``preset=cpu_demo`` sets 512: on a software renderer the 2048 map is most of
            a DMC frame's cost, and a 512 map moves shadow edges on a handful of pixels.

    Examples:
        >>> env = RunEnvSettings(task="cartpole_swingup")
        >>> env.action_repeat, env.time_limit  # the DMC suite's
        (2, 1000)
    """

    task: str = setting("walker_walk")
    from_pixels: bool = setting(EnvSettings.from_pixels)
    image_size: int = setting(EnvSettings.image_size, min=1)
    action_repeat: int | None = setting(None, min=1)
    time_limit: int | None = setting(None, min=1)
    num_envs: int = setting(16, min=1)
    backend: str = setting("serial", choices=ENV_BACKENDS)
    shadow_size: int | None = setting(EnvSettings.shadow_size, min=1)
    path: ClassVar[str] = "env"

    def __post_init__(self) -> None:
        if (self.time_limit is None or self.action_repeat is None) and isinstance(self.task, str) and self.task:
            suite = suite_of(self.task)
            if self.time_limit is None:
                self.time_limit = suite.time_limit
            if self.action_repeat is None:
                self.action_repeat = suite.action_repeat
        self.validate()

    def validate(self) -> None:
        """Raise one error naming the first bad setting (``env.<name>``)."""
        super().validate()
        if not self.task:
            raise ValueError("env.task must name an environment, e.g. 'walker_walk'; got ''.")
        if self.time_limit < self.action_repeat:
            raise ValueError(
                f"env.time_limit must be >= env.action_repeat ({self.action_repeat}) frames, got {self.time_limit}."
            )
        suite_of(self.task).check_shadow_size(self.task, self.shadow_size, name="env.shadow_size")

    def env_fields(self, seed: int, *, from_pixels: bool | None = None) -> dict:
        """The :class:`~torchrl_r2.envs.EnvSettings` fields of one env of the run (``make_env(task, **fields)``).

        Args:
            seed (int): The env's seed.
            from_pixels (bool, optional): Replaces :attr:`from_pixels` (the random
                baseline steps the state vector). Defaults to ``None``: the run's.

        Examples:
            >>> RunEnvSettings(task="cartpole_balance").env_fields(3)["seed"]
            3
        """
        shared = ("from_pixels", "image_size", "action_repeat", "time_limit", "shadow_size")
        fields = {name: getattr(self, name) for name in shared}
        if from_pixels is not None:
            fields["from_pixels"] = from_pixels
        return {**fields, "seed": seed}


@dataclass
class TrainSettings(_Group):
    """Collection, replay and the learner's schedule (recipe group ``train``).

    Args:
        steps (int): Environment frames to train for. Defaults to ``1_010_000``.
        steps_per_collect (int): Agent steps per env between two update phases. Defaults to ``4``.
        collection (str): One of :data:`COLLECTION_MODES`. ``"sync"``: collect
            ``steps_per_collect`` steps per env, then train, in turn, in this process
            (bitwise reproducible on one CPU type). ``"async"``: a TorchRL
            ``AsyncCollector`` steps the envs in a process of its own with a copy of the
            policy, collecting the next batch while the learner trains on the frames
            stored so far. The train ratio still holds: the learner runs the updates the
            stored frames allow and then waits for the next batch when it is ahead; the
            collector, one batch ahead at most, waits for the learner to take its batch. Not reproducible bitwise (the
            policy weights reach the collector while it steps). Defaults to ``"sync"``.
        weight_sync_every (int): With ``collection="async"``, learner updates between
            two copies of the policy weights to the collector (TorchRL's weight sync,
            ``update_policy_weights_``). Defaults to ``16``.
        batch_size (int): Sequences per batch ``B``. Defaults to ``16``.
        batch_length (int): Steps per sequence ``T``. Defaults to ``64``.
        train_ratio (float): Replayed steps per policy step (``B*T`` per update). Defaults to ``512``.
        replay_capacity (int): Frames kept in replay (over all envs; an episode of
            ``n`` agent steps is ``n + 1`` frames). Defaults to ``500_000`` (the
            authors' code; the paper says 5e6).
        replay_memmap (bool): Memory-mapped replay storage in the run directory
            (large capacities). Defaults to ``False``.
        replay_device (str): Where replay lives: ``"cpu"`` (sampled slices go to a
            CUDA learner through pinned memory, without blocking) or the learner's CUDA
            device (``"cuda"``, as the authors keep it: no copy per update). Pixels
            stay uint8 until the encoder either way. Defaults to ``"cpu"``.
        random_shift (int): Maximum shift in pixels of a random-shift augmentation
            (:class:`~torchrl_r2.transforms.RandomShift`, one shift per sequence)
            applied to every replay batch before the update; ``0`` turns it off. The
            paper's "R2-Dreamer + DA" ablation sets it (preset ``r2dreamer_da``: 3, as
            DreamerPro). Pixels only. Defaults to ``0``.
        latent_write_back (bool): After each update, write the training posterior back
            into the replay rows of the batch, so later slices start from a fresh
            latent (the authors' current code). ``False`` keeps the acting-time latent
            (their paper-era behaviour). Defaults to ``True``.
        slices (str): What a replay slice of ``batch_length + 1`` frames may span
            (:func:`~torchrl_r2.training.replay.make_replay_buffer`): ``"stream"``, an
            env's whole stream, across episode ends, with the RSSM restarting at each
            first frame (the authors'), or ``"episode"``, one episode (TorchRL's usual
            choice; episodes must then be at least ``batch_length + 1`` frames).
            Defaults to ``"stream"``.
        episode_starts (str): Where the learner's RSSM rollout restarts from zeros
            (:func:`~torchrl_r2.training.frames.learner_batch`): ``"encode"``, on the
            step into an episode's first frame, which is encoded, and its first action
            used, as the acting policy does (the authors'), or ``"torchrl"``, on the
            step out of it (TorchRL's transition convention: the first frame is not
            encoded and the first action is dropped; needs ``slices="episode"``).
            Defaults to ``"encode"``.
        max_nonfinite_skips (int): Learner updates in a row skipped for a NaN/inf (in
            the batch, a loss or the gradient norm) after which the run stops with
            ``NonFiniteUpdateError``, keeping its last good checkpoint. Defaults to ``10``.
        compile (str): ``"off"`` (eager), ``"regional"`` (``torch.compile`` of the
            per-step cells: the RSSM posterior step and the imagination step, see
            :mod:`torchrl_r2.regional_compile`) or ``"full"`` (the whole update, compiled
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

    Examples:
        >>> TrainSettings().updates_per_step  # 512 replayed steps per policy step, 16 x 64 per update
        0.5
    """

    steps: int = setting(1_010_000, min=1)
    steps_per_collect: int = setting(4, min=1)
    collection: str = setting("sync", choices=COLLECTION_MODES)
    weight_sync_every: int = setting(16, min=1)
    batch_size: int = setting(16, min=1)
    batch_length: int = setting(64, min=2)
    train_ratio: float = setting(512.0, above=0)
    replay_capacity: int = setting(500_000)
    replay_memmap: bool = setting(False)
    replay_device: str = setting("cpu")
    random_shift: int = setting(0, min=0)
    latent_write_back: bool = setting(True)
    slices: str = setting("stream", choices=tuple(SLICES))
    episode_starts: str = setting("encode", choices=EPISODE_STARTS)
    max_nonfinite_skips: int = setting(10, min=1)
    compile: str = setting("off")
    mixed_precision: bool | str = setting("auto")
    retain_cpu_memory: bool = setting(True)
    path: ClassVar[str] = "train"

    def __post_init__(self) -> None:
        if isinstance(self.compile, bool):  # the old setting: True compiled the whole update
            self.compile = resolve_compile_mode(self.compile, "train.compile")
        self.validate()

    def validate(self) -> None:
        """Raise one error naming the first bad setting (``train.<name>``)."""
        super().validate()
        resolve_compile_mode(self.compile, "train.compile")
        if not (isinstance(self.mixed_precision, bool) or self.mixed_precision == "auto"):
            raise ValueError(
                f"train.mixed_precision={self.mixed_precision!r} is unknown; choose 'auto' (bf16 where the device "
                "computes it natively), True or False."
            )
        if self.episode_starts == "torchrl" and self.slices != "episode":
            raise ValueError(
                "train.episode_starts='torchrl' restarts the RSSM after an episode's first frame and cannot "
                "handle a slice that runs into the next episode; use it with train.slices='episode' "
                f"(got train.slices={self.slices!r})."
            )

    @property
    def updates_per_step(self) -> float:
        """Learner updates per agent step: ``train_ratio / (B * T)``."""
        return self.train_ratio / (self.batch_size * self.batch_length)


@dataclass
class EvalSettings(_Group):
    """Evaluations during and at the end of the run (recipe group ``eval``).

    Args:
        every (int): Frames between evaluations (also one at frame 0). Defaults to ``10_000``.
        episodes (int): Evaluation episodes (separate envs, mode action). Defaults to ``10``.
        final_episodes (int): Episodes of the evaluation at the end of the run, on
            fresh envs seeded ``seed + 1_000_000 + i`` (the evaluation envs' seeds).
            It is the run's last point of ``eval.jsonl`` and ``curve.png``, and
            ``summary.json`` gives its mean, sample std (``ddof=1``) and standard
            error. Defaults to ``10``.
        random_baseline (bool): Also evaluate the uniform random policy (a seeded
            generator) on ``random_episodes`` envs seeded as the final evaluation's
            (the first ``final_episodes`` are the final evaluation's seeds), with its
            task, action repeat and episode length, on the state vector where the
            suite has one (no rendering: the same rewards and done flags). It goes to
            ``summary.json``, ``curve.png`` (a horizontal line) and the run's last
            line, which says whether the final return is above random's mean by 3 of
            its standard errors (:func:`~torchrl_r2.training.eval.verdict`).
            Defaults to ``False``.
        random_episodes (int): Episodes of the random baseline, at least
            ``final_episodes``: the random policy's returns vary a lot, and its
            standard error sets the bar the final return must clear. Defaults to ``100``.
        video_every (int): Write an eval video every this many evaluations (``0``:
            never). Defaults to ``5``.
        background (bool): Run the periodic evaluations in their own process
            (:class:`~torchrl_r2.training.eval.EvalProcess`) on a copy of the
            weights, so that training does not stop for them; each keeps the frame
            count it was requested at, and gives the same returns as in the training
            process (the same weights, env seeds and random state). A checkpoint and
            the final evaluation (in the training process) wait for the pending ones.
            Defaults to ``False``.

    Examples:
        >>> EvalSettings(every=50).episodes
        10
    """

    every: int = setting(10_000, min=1)
    episodes: int = setting(10, min=1)
    final_episodes: int = setting(10, min=1)
    random_baseline: bool = setting(False)
    random_episodes: int = setting(100, min=1)
    video_every: int = setting(5, min=0)
    background: bool = setting(False)
    path: ClassVar[str] = "eval"

    def validate(self) -> None:
        """Raise one error naming the first bad setting (``eval.<name>``)."""
        super().validate()
        if self.random_baseline and self.random_episodes < self.final_episodes:
            raise ValueError(
                f"eval.random_episodes={self.random_episodes} must be at least eval.final_episodes="
                f"{self.final_episodes}: the random baseline runs on the final evaluation's env seeds and more."
            )


@dataclass
class LoggerSettings(_Group):
    """Training metrics (recipe group ``logger``).

    Args:
        backend (str): One of :data:`LOGGER_BACKENDS`. Defaults to ``"csv"``.
        log_every (int): Frames between training-metric logs. Defaults to ``5_000``.
        wandb_mode (str): ``"offline"`` (no network), ``"online"`` or ``"disabled"``.
            Defaults to ``"offline"``.

    Examples:
        >>> LoggerSettings(backend="none").log_every
        5000
    """

    backend: str = setting("csv", choices=LOGGER_BACKENDS)
    log_every: int = setting(5_000, min=1)
    wandb_mode: str = setting("offline", choices=("offline", "online", "disabled"))
    path: ClassVar[str] = "logger"


@dataclass
class CheckpointSettings(_Group):
    """Checkpoints (recipe group ``checkpoint``).

    Args:
        every (int): Frames between checkpoints (and one at the end). Defaults to ``50_000``.
        keep (int): Checkpoints kept on disk. Defaults to ``2``.

    Examples:
        >>> CheckpointSettings(keep=3).every
        50000
    """

    every: int = setting(50_000, min=1)
    keep: int = setting(2, min=1)
    path: ClassVar[str] = "checkpoint"
