"""Memory Maze from pixels: 64x64 egocentric frames, six discrete actions, through its dm_env tasks.

What the authors run (their ``envs/memorymaze.py`` and ``configs/env/memorymaze.yaml``): gym 0.26's
``memory_maze:MemoryMaze-<9x9|11x11|13x13|15x15>-v0`` (the image-only task, seeded
``seed + env index``), one env, train ratio 512, the 12M model. Their config says
``action_repeat: 2`` and ``time_limit: 4000``, but their Memory Maze wrapper ignores
the repeat: **each agent step is one Memory Maze step**. Their trainer still counts
2 frames per agent step, and their ``TimeLimit`` cuts episodes at ``4000 // 2 = 2000``
agent steps; the budget of ``1.001e8`` frames is ``5.005e7`` agent steps.

What this suite does, and what "frames" means here:

* A frame is one Memory Maze step (one 4 Hz control step, 0.25 s of simulated time,
  one rendered image). The suite's default ``action_repeat`` is 1, so the default env
  gives the authors' data, one Memory Maze step per agent step, and the run's frame
  counter (``train.steps``: agent steps times ``action_repeat``) counts Memory
  Maze steps. The authors' counter reports twice as many: their ``1.001e8`` frames are
  ``50_050_000`` frames here (``env=memorymaze`` sets ``train.steps`` to that), and
  their curves' x-axis is twice ours for the same data.
* The default ``time_limit`` is 2000 frames (the authors' ``4000 // 2``). An episode
  ends at whichever limit comes first, the suite's or the task's own (250 s at 4 Hz
  for 9x9: 1000 steps; 11x11 2000; 13x13 3000; 15x15 4000): 1000 steps for 9x9 and
  2000 for the three larger mazes, as in the authors' runs. (The "4,000-step
  episodes" sometimes quoted are the 15x15 task's own limit, or 2000 steps counted
  as 4000 frames; no size runs 4000 steps in the authors' code.)
* ``action_repeat`` is honoured when asked for: ``action_repeat=k`` applies each
  action for ``k`` Memory Maze steps (rewards summed, stopping at the episode's end)
  and shows the last image; ``time_limit`` stays in Memory Maze steps. Memory Maze
  renders its camera on every step, so a repeat saves no rendering. The authors'
  setting is ``action_repeat=1``, not 2: a user asking for 2 gets a real repeat.
* Memory Maze has no terminal state: its dm_env ends an episode only at the time
  limit, with a ``LAST`` step of discount 1 (the rolling ball's aliveness is always 0,
  so the maze task's failure termination never fires, and composer raises on a
  physics error). Every episode end is a truncation (``"truncated"``, never
  ``"terminated"``), as in the authors' wrapper (its ``is_terminal`` is always
  ``False``).
* Seeding: ``seed`` builds the task with ``seed=seed``, as the authors'
  ``gym.make(..., seed=seed)`` does; the sequence of mazes, targets and spawn points
  follows it. labmaze takes its generator's seed from that ``RandomState`` when the
  task is built, so ``env.set_seed(s)`` rebuilds the task (about 1.3 s here).
* Observations: pixels only (``"pixels"`` uint8 ``(3, H, W)``), the task's
  ``"image"`` with the current target's colour drawn as a border (Memory Maze's
  default, and the image of the authors' image-only task), rendered at
  ``image_size`` (the task's ``camera_resolution``). The ``"target_color"`` vector
  is not exposed (the authors' task has only the image).
* Actions: ``Categorical(6)`` indices (noop, forward, left, right, forward-left,
  forward-right); :func:`~torchrl_r2.envs.make_env` turns them into one-hot actions.

Cost here (2 shared CPU cores, Mesa llvmpipe): a step is about 25 ms (physics and the
render), a reset about 1.2 s (a new maze: the MJCF model is recompiled), a build about
1.4 s, and each env holds about 0.85 GB of resident memory (1, 2 and 3 envs in one
process: 1.7, 2.5 and 3.4 GB), so the 10 evaluation envs of ``env=memorymaze`` need
about 9 GB.

Requirements: the ``memorymaze`` extra (memory-maze 1.0.3, gym 0.26.2, dm_control
1.0.28, mujoco 3.3.0). We step the dm_env tasks and never gym, but
``import memory_maze`` registers its gym envs and re-raises the ``ImportError`` when
the legacy ``gym`` package is missing, so gym is a real dependency (importing it
prints gym's deprecation notice on stderr). memory_maze is imported lazily: import
torchrl/tensordict before it in every process (the other order segfaults under
``MUJOCO_GL=egl``: docs/training.md, "Headless rendering and import order").
"""

from __future__ import annotations

import os
from collections.abc import Callable

import numpy as np
import torch
from torchrl.data import Categorical
from torchrl.envs import InitTracker, TransformedEnv

from torchrl_r2.envs.base import ActionRepeatEnv, FrameStep
from torchrl_r2.envs.requirements import require_extra
from torchrl_r2.envs.suites import EnvSettings, Suite, register_suite

os.environ.setdefault("MUJOCO_GL", "egl")

__all__ = [
    "MEMORY_MAZE",
    "MEMORY_MAZE_TASKS",
    "MemoryMazeEnv",
    "build_memory_maze",
    "is_memory_maze_task",
    "memory_maze_task_name",
]

MEMORY_MAZE_TASKS: tuple[str, ...] = (
    "memory_maze_9x9",
    "memory_maze_11x11",
    "memory_maze_13x13",
    "memory_maze_15x15",
)
"""The four maze sizes of the paper; each is the ``memory_maze.tasks`` builder of that name."""

_NUM_ACTIONS = 6


def memory_maze_task_name(task: str) -> str:
    """Returns the name in :data:`MEMORY_MAZE_TASKS` for it or for the reference's ``"memorymaze_<size>"``.

    Args:
        task (str): ``"memory_maze_9x9"``, or ``"memorymaze_9x9"`` (the authors'
            ``task`` setting).

    Returns:
        str: the name in :data:`MEMORY_MAZE_TASKS`.

    Raises:
        ValueError: not a Memory Maze size; the message lists the tasks.

    Examples:
        >>> memory_maze_task_name("memorymaze_15x15"), memory_maze_task_name("memory_maze_9x9")
        ('memory_maze_15x15', 'memory_maze_9x9')
    """
    name = task.replace("memorymaze_", "memory_maze_", 1) if isinstance(task, str) else task
    if name in MEMORY_MAZE_TASKS:
        return name
    tasks = ", ".join(MEMORY_MAZE_TASKS)
    raise ValueError(
        f"task must be a Memory Maze task, one of {tasks} (or 'memorymaze_9x9', the reference's "
        f"spelling); got {task!r}."
    )


def is_memory_maze_task(task: str) -> bool:
    """Whether ``task`` names a Memory Maze task (``"memory_maze_9x9"`` or ``"memorymaze_9x9"``).

    The Memory Maze suite's predicate in :data:`~torchrl_r2.envs.SUITES`. No
    dm_control suite domain is called ``memory`` or ``memorymaze``, so the names are
    not DMC ``"<domain>_<task>"`` pairs.

    Examples:
        >>> is_memory_maze_task("memorymaze_11x11"), is_memory_maze_task("memory_maze_10x10")
        (True, False)
    """
    try:
        memory_maze_task_name(task)
    except ValueError:
        return False
    return True


class MemoryMazeEnv(ActionRepeatEnv):
    """TorchRL env around a Memory Maze dm_env task: its egocentric image, six index actions.

    The :class:`~torchrl_r2.envs.base.ActionRepeatEnv` loop (see the module docstring
    for what the defaults reproduce): each :meth:`step` applies the action
    ``action_repeat`` times (1 by default), sums the rewards and stops at the task's
    episode end, then emits the last image. The episode is truncated after
    ``time_limit // action_repeat`` agent steps or at the task's own time limit,
    whichever comes first; it is never terminated.

    Args:
        make_task (callable): ``make_task(seed=..., camera_resolution=...)`` returns the
            dm_env task, e.g. ``memory_maze.tasks.memory_maze_9x9``. Called again by
            ``set_seed``.
        seed (int, optional): Seed of the task (mazes, targets, spawn points). Defaults to ``0``.
        image_size (int, optional): Square frame size (the camera's resolution).
            Defaults to ``64``.
        action_repeat (int, optional): Memory Maze steps per agent step. Defaults to
            ``None``: the :data:`MEMORY_MAZE` entry's (the authors' code: one).
        time_limit (int, optional): Episode length in Memory Maze steps. Defaults to
            ``None``: the :data:`MEMORY_MAZE` entry's (the authors' ``4000 // 2``).
        device (torch.device or str, optional): Output device. Defaults to ``"cpu"``.
        from_pixels (bool, optional): Must be ``True``: Memory Maze has no state vector.
            Defaults to ``True``.

    Keys written (reset and step): ``"pixels"`` uint8 ``(3, image_size, image_size)``,
    ``"done"``, ``"terminated"`` (always ``False``), ``"truncated"`` bool ``(1,)``; step
    also writes ``"reward"`` float32 ``(1,)``. Step reads ``"action"``, an int64 index
    ``()`` in ``[0, 6)``.

    Examples:
        >>> from memory_maze import tasks
        >>> env = MemoryMazeEnv(tasks.memory_maze_9x9, seed=1, image_size=32, time_limit=3)
        >>> rollout = env.rollout(10)
        >>> print(rollout["pixels"].shape, env.action_spec.n, rollout["next", "truncated"].squeeze(-1).tolist())
        torch.Size([3, 3, 32, 32]) 6 [False, False, True]
        >>> env.close()
    """

    def __init__(
        self,
        make_task: Callable,
        *,
        seed: int = 0,
        image_size: int = EnvSettings.image_size,
        action_repeat: int | None = None,
        time_limit: int | None = None,
        device: torch.device | str = "cpu",
        from_pixels: bool = True,
    ):
        super().__init__(
            **MEMORY_MAZE.episode(action_repeat, time_limit),
            from_pixels=from_pixels,
            image_size=image_size,
            device=device,
        )
        self._make_specs(Categorical(_NUM_ACTIONS, shape=(), dtype=torch.int64))
        self._make_task = make_task
        self._env = None
        self._image = None
        self._build(seed)

    def _build(self, seed: int) -> None:
        if self._env is not None:
            self._env.close()
        self._env = env = self._make_task(seed=seed, camera_resolution=self.image_size)
        num_values = getattr(env.action_spec(), "num_values", None)
        image = env.observation_spec()["image"]
        if num_values != _NUM_ACTIONS or image.shape != (self.image_size, self.image_size, 3):
            raise ValueError(
                f"make_task must build a Memory Maze task with {_NUM_ACTIONS} discrete actions and an "
                f"(image_size, image_size, 3) = {(self.image_size,) * 2 + (3,)} 'image'; got "
                f"{env.action_spec()!r} and an 'image' of shape {image.shape}."
            )

    @property
    def task_env(self):
        """The wrapped dm_env task (Memory Maze's wrappers over a ``composer.Environment``)."""
        return self._env

    def _observe(self) -> torch.Tensor:
        # (H, W, 3) -> (3, H, W), contiguous copy
        return torch.from_numpy(np.ascontiguousarray(self._image.transpose(2, 0, 1)))

    def _reset_frame(self) -> None:
        self._image = self._env.reset().observation["image"]

    def _prepare_action(self, action: np.ndarray) -> int:
        return int(action)

    def _frame_step(self, action: int) -> FrameStep:
        timestep = self._env.step(action)
        self._image = timestep.observation["image"]
        # No terminal states: the task's only episode end is its time limit (module docstring).
        return FrameStep(timestep.reward, terminated=False, truncated=timestep.last())

    def seed_env(self, seed: int | None) -> None:
        if seed is not None:
            self._build(seed)

    def close(self, *, raise_if_closed: bool = True) -> None:
        """Frees the task's physics."""
        if getattr(self, "_env", None) is not None:
            self._env.close()
            self._env = None
        super().close(raise_if_closed=raise_if_closed)


def build_memory_maze(task: str, settings: EnvSettings) -> TransformedEnv:
    """The :data:`MEMORY_MAZE` entry's builder: a Memory Maze task as the R2-Dreamer authors'
    ``envs/memorymaze.py`` builds it.

    ``memory_maze.tasks.<task>(seed=seed)`` (the dm_env task behind gym's
    ``MemoryMaze-<size>-v0``) in :class:`MemoryMazeEnv` and an
    :class:`~torchrl.envs.InitTracker`. With the :data:`MEMORY_MAZE` entry's defaults,
    one agent step is one Memory Maze step and episodes end after 2000 steps or at the
    task's own limit (9x9: 1000), as in the authors' runs; see the module docstring for
    the frame count. Index actions: :func:`~torchrl_r2.envs.make_env`, which builds it,
    adds one-hot actions.

    Args:
        task (str): One of :data:`MEMORY_MAZE_TASKS` (or ``"memorymaze_9x9"`` ...).
        settings (EnvSettings): Resolved (:meth:`~torchrl_r2.envs.Suite.resolved`).

    Keys written: those of :class:`MemoryMazeEnv` plus ``"is_init"`` bool ``(1,)``.

    Raises:
        ValueError: ``task`` is not a Memory Maze task, or ``from_pixels=False``.
        ImportError: memory_maze (or gym, which it imports) is not installed (the
            ``memorymaze`` extra).

    Examples:
        >>> env = build_memory_maze("memory_maze_9x9", MEMORY_MAZE.resolved(EnvSettings(image_size=32)))
        >>> env.base_env.max_agent_steps == MEMORY_MAZE.time_limit // MEMORY_MAZE.action_repeat
        True
        >>> env.close()
    """
    name = memory_maze_task_name(task)
    if not settings.from_pixels:
        raise ValueError(f"Memory Maze ({task!r}) has no state vector; use from_pixels=True.")
    require_extra(
        "memory_maze",
        "memorymaze",
        "torchrl_r2.envs.memory_maze needs memory-maze 1.0.3 with gym==0.26.2 (memory_maze imports it) "
        "and dm_control 1.0.28 / mujoco 3.3.0",
    )
    require_extra("gym", "memorymaze", "memory_maze imports the legacy gym package and needs gym==0.26.2")
    from memory_maze import tasks

    env = MemoryMazeEnv(getattr(tasks, name), seed=settings.seed, **settings.frame_options())
    return TransformedEnv(env, InitTracker())


# One Memory Maze step per agent step and 2000-step episodes: the authors' data (the module docstring).
#: Memory Maze's entry of :data:`~torchrl_r2.envs.SUITES`: its defaults are written here only.
MEMORY_MAZE = register_suite(
    Suite(
        name="memorymaze",
        title="Memory Maze",
        build=build_memory_maze,
        time_limit=2000,
        action_repeat=1,
        tasks=MEMORY_MAZE_TASKS,
        accepts=is_memory_maze_task,
    )
)
