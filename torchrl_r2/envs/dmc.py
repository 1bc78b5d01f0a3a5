"""DeepMind Control Suite environments with the action repeat below the renderer.

R2-Dreamer (and DreamerV3) act on DMC with ``action_repeat=2`` and one 64x64 frame
per agent step (the authors' ``envs/dmc.py`` and ``configs/env/dmc_vision.yaml``).

Why not TorchRL's ``DMControlWrapper(frame_skip=2, from_pixels=True)``: its frame
skip calls dm_control's pixel wrapper once per sub-step, so it renders (and throws
away) a frame on every physics step. Rendering is the whole cost on CPU (walker: about
20 frames/s, physics about 2,000 steps/s), which gives 0.48x the raw dm_control loop
(``benchmarks/RESULTS.md``, environment throughput). :class:`DMCEnv` steps the ``control.Environment`` ``action_repeat``
times, sums the rewards, and renders once. It also emits the project's format
directly (uint8 ``(3, H, W)`` pixels, float32 reward/observation, actions in
``[-1, 1]``) without a chain of dtype/permute transforms. The throughput against the
raw loop is measured by ``benchmarks/bench_env.py``.

dm_control is imported lazily: import torchrl/tensordict before dm_control in every
process (the other order segfaults under ``MUJOCO_GL=egl``: docs/training.md, "Headless
rendering and import order").

Compatibility: dm_control 1.0.28's quadruped calls ``np.in1d``, which NumPy 2.4 removed
(``AttributeError`` at the first observation). When it is missing, loading a quadruped
task aliases it to ``np.isin`` (identical on the 1-D sensor-type array it is used on).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import torch
from torchrl.data import Bounded
from torchrl.envs import InitTracker, TransformedEnv

from torchrl_r2.envs.base import ActionRepeatEnv, FrameStep
from torchrl_r2.envs.requirements import require_dm_control
from torchrl_r2.envs.suites import OBSERVATION_KEYS, SUITES, EnvSettings, Suite, register_suite

os.environ.setdefault("MUJOCO_GL", "egl")

__all__ = [
    "DMC",
    "DMC_TASKS",
    "DMCEnv",
    "DMCSettings",
    "build_dmc",
    "default_camera",
    "dmc_env",
    "is_dmc_task",
    "split_dmc_task",
]

DMC_TASKS: tuple[str, ...] = (
    "acrobot_swingup",
    "ball_in_cup_catch",
    "cartpole_balance",
    "cartpole_balance_sparse",
    "cartpole_swingup",
    "cartpole_swingup_sparse",
    "cheetah_run",
    "finger_spin",
    "finger_turn_easy",
    "finger_turn_hard",
    "hopper_hop",
    "hopper_stand",
    "pendulum_swingup",
    "quadruped_run",
    "quadruped_walk",
    "reacher_easy",
    "reacher_hard",
    "walker_run",
    "walker_stand",
    "walker_walk",
)
"""The 20 DMC tasks of the paper (reference ``runs/dmc.sh``)."""

_CAMERAS = {"quadruped": 2, "fish": 3}


def _alias_numpy_in1d() -> None:
    """Restores ``np.in1d`` (removed in NumPy 2.4) as ``np.isin`` for dm_control's quadruped."""
    if not hasattr(np, "in1d"):
        np.in1d = np.isin


def split_dmc_task(task: str) -> tuple[str, str]:
    """Splits ``"<domain>_<task>"`` into the dm_control suite's ``(domain, task)`` pair.

    Matches the name against ``suite.ALL_TASKS``, which agrees with the rule of the
    authors' ``envs/dmc.py`` (the last two words are the task when the name holds
    ``sparse`` or ``finger_turn``, else the last word) on every paper task and also
    covers names such as ``"humanoid_run_pure_state"``.

    Args:
        task (str): e.g. ``"ball_in_cup_catch"``.

    Returns:
        tuple[str, str]: ``(domain, task)``.

    Raises:
        ValueError: not a suite pair; the message lists :data:`DMC_TASKS` and the
            tasks of the DMC-Subtle entry of :data:`~torchrl_r2.envs.SUITES`.

    Examples:
        >>> split_dmc_task("ball_in_cup_catch"), split_dmc_task("cartpole_balance_sparse")
        (('ball_in_cup', 'catch'), ('cartpole', 'balance_sparse'))
    """
    require_dm_control()
    from dm_control import suite

    pairs = {f"{domain}_{name}": (domain, name) for domain, name in suite.ALL_TASKS}
    if task not in pairs:
        subtle = SUITES["dmc_subtle"].tasks if "dmc_subtle" in SUITES else ()
        raise ValueError(
            f"task must be a DMC '<domain>_<task>' name (a dm_control suite pair); got {task!r}. "
            f"The paper's tasks are: {', '.join(DMC_TASKS)} "
            "(any other dm_control suite pair such as 'point_mass_easy' works too); "
            f"the DMC-Subtle tasks, their own suite ({', '.join(subtle)}), build with make_env."
        )
    return pairs[task]


def is_dmc_task(task: str) -> bool:
    """Whether ``task`` names a dm_control suite pair (``"walker_walk"``, ``"point_mass_easy"``).

    The DMC suite's predicate in :data:`~torchrl_r2.envs.SUITES`: the paper's
    :data:`DMC_TASKS` and every other ``"<domain>_<task>"`` pair of
    ``suite.ALL_TASKS``. The DMC-Subtle names are their own suite.

    Args:
        task (str): a task name.

    Returns:
        bool: ``True`` for a suite pair; without dm_control, for :data:`DMC_TASKS` only.

    Examples:
        >>> is_dmc_task("humanoid_run"), is_dmc_task("reacher_subtle"), is_dmc_task("assembly-v3")
        (True, False, False)
    """
    if task in DMC_TASKS:
        return True
    try:
        split_dmc_task(task)
    except (ValueError, ImportError):
        return False
    return True


def default_camera(domain: str) -> int:
    """Camera id the reference renders for a DMC domain: 2 for quadruped, 3 for fish, else 0.

    Args:
        domain (str): dm_control suite domain name, e.g. ``"walker"``.

    Returns:
        int: the camera id.

    Examples:
        >>> default_camera("quadruped"), default_camera("walker")
        (2, 0)
    """
    return _CAMERAS.get(domain, 0)


class DMCEnv(ActionRepeatEnv):
    """TorchRL env around a dm_control ``control.Environment``, one render per agent step.

    The :class:`~torchrl_r2.envs.base.ActionRepeatEnv` loop: each :meth:`step`
    applies the action ``action_repeat`` times (rewards summed, stopping early at the
    end of a dm_control episode), then renders one frame. The episode is truncated
    after ``time_limit // action_repeat`` agent steps (reference ``TimeLimit``); it is
    terminated only when dm_control ends it with discount 0. Actions in ``[-1, 1]``
    are mapped affinely onto the dm_control action bounds without clipping (reference
    ``NormalizeActions``; unbounded dimensions pass through).

    Args:
        env (dm_control.rl.control.Environment): the environment to wrap.
        from_pixels (bool, optional): emit ``"pixels"`` (rendered) instead of
            ``"observation"`` (proprio, never rendered). Defaults to ``True``.
        image_size (int, optional): square frame size. Defaults to ``64``.
        action_repeat (int, optional): physics control steps per agent step. Defaults
            to ``None``: the :data:`DMC` entry's.
        camera_id (int, optional): camera rendered in pixel mode. Defaults to ``0``.
        time_limit (int, optional): episode length in frames (control steps). Defaults
            to ``None``: the :data:`DMC` entry's.
        device (torch.device or str, optional): output device. Defaults to ``"cpu"``.

    Keys written (reset and step): ``"pixels"`` uint8 ``(3, image_size, image_size)``
    or ``"observation"`` float32 ``(O,)`` (the dm_control observations flattened and
    concatenated in their dict order), ``"done"``, ``"terminated"``, ``"truncated"``
    bool ``(1,)``; step also writes ``"reward"`` float32 ``(1,)``. Step reads
    ``"action"`` float32 ``(A,)``.

    Examples:
        >>> from dm_control import suite
        >>> env = DMCEnv(suite.load("cartpole", "balance"), image_size=32)
        >>> td = env.rand_step(env.reset())
        >>> print(td["pixels"].shape, td["next", "reward"].dtype)
        torch.Size([3, 32, 32]) torch.float32
    """

    def __init__(
        self,
        env,
        *,
        from_pixels: bool = True,
        image_size: int = EnvSettings.image_size,
        action_repeat: int | None = None,
        camera_id: int = 0,
        time_limit: int | None = None,
        device: torch.device | str = "cpu",
    ):
        super().__init__(
            **DMC.episode(action_repeat, time_limit), from_pixels=from_pixels, image_size=image_size, device=device
        )
        self._env = env
        self.camera_id = camera_id
        self._timestep = None

        bounds = env.action_spec()
        low = np.broadcast_to(getattr(bounds, "minimum", -np.inf), bounds.shape)
        high = np.broadcast_to(getattr(bounds, "maximum", np.inf), bounds.shape)
        finite = np.isfinite(low) & np.isfinite(high)
        # (A,) affine map a -> low + (a + 1) * (high - low) / 2 on bounded dimensions
        self._action_low = np.where(finite, low, -1.0)
        self._action_half_range = np.where(finite, (high - low) / 2, 1.0)
        state_dim = sum(int(np.prod(spec.shape)) for spec in env.observation_spec().values())
        self._make_specs(Bounded(-1.0, 1.0, shape=bounds.shape, dtype=torch.float32), state_dim)

    @property
    def physics(self):
        """dm_control ``Physics`` of the wrapped environment (e.g. for videos)."""
        return self._env.physics

    def _observe(self) -> torch.Tensor:
        if self.from_pixels:
            size = self.image_size
            frame = self._env.physics.render(size, size, camera_id=self.camera_id)
            # (H, W, 3) -> (3, H, W), contiguous copy (dm_control returns a flipped view)
            return torch.from_numpy(np.ascontiguousarray(frame.transpose(2, 0, 1)))
        # (O,) concatenation of the flattened proprio entries
        parts = [np.asarray(v, dtype=np.float32).ravel() for v in self._timestep.observation.values()]
        return torch.from_numpy(np.concatenate(parts))

    def _reset_frame(self) -> None:
        self._timestep = self._env.reset()

    def _prepare_action(self, action: np.ndarray) -> np.ndarray:
        # (A,) [-1, 1] -> dm_control bounds
        return self._action_low + (action.astype(np.float64) + 1.0) * self._action_half_range

    def _frame_step(self, action: np.ndarray) -> FrameStep:
        self._timestep = timestep = self._env.step(action)
        # dm_control's own time limit is lifted (build_dmc): an episode end without
        # discount 0 is still a truncation.
        terminated = bool(timestep.last() and timestep.discount == 0)
        return FrameStep(timestep.reward, terminated=terminated, truncated=timestep.last() and not terminated)

    def seed_env(self, seed: int | None) -> None:
        if seed is not None:
            _reseed_task(self._env.task, seed)


def _reseed_task(task, seed: int) -> None:
    """Give a dm_control task a fresh ``np.random.RandomState(seed)``: its initial states follow ``seed``.

    dm_control takes a task's random state only at construction (``random=``) and
    exposes it read-only (``task.random``); an env built once and seeded later
    (TorchRL's ``set_seed``) has no public way to replace it, so this one place
    assigns the task's ``_random``. (Reseeding ``task.random`` in place would also
    reseed a ``RandomState`` the caller shared with the task.)
    """
    task._random = np.random.RandomState(seed)


def dmc_env(dm_env, settings: EnvSettings, *, camera_id: int = 0) -> TransformedEnv:
    """A dm_control ``control.Environment`` (its own time limit lifted) as the package's env.

    :class:`DMCEnv` (action repeat below a single render, truncation after
    ``settings.time_limit`` frames) and an :class:`~torchrl.envs.InitTracker`: what the
    DMC and the DMC-Subtle builders return. ``settings.shadow_size`` (when set) replaces the
    model's shadow-map size (dm_control's scenes: 2048) before anything is rendered.

    Args:
        dm_env: The environment, loaded with ``time_limit=inf``.
        settings (EnvSettings): Resolved (:meth:`~torchrl_r2.envs.Suite.resolved`).
        camera_id (int, optional): Camera to render. Defaults to ``0``.

    Examples:
        >>> from dm_control import suite
        >>> env = dmc_env(suite.load("cartpole", "balance"), DMC.resolved(EnvSettings(from_pixels=False)))
        >>> type(env.base_env).__name__, env.base_env.max_agent_steps == DMC.time_limit // DMC.action_repeat
        ('DMCEnv', True)
    """
    if settings.shadow_size is not None:  # a positive int: EnvSettings checks it
        # read when the physics makes its GL context, at its first render (none has happened yet)
        dm_env.physics.model.vis.quality.shadowsize = settings.shadow_size
    env = DMCEnv(dm_env, from_pixels=settings.from_pixels, camera_id=camera_id, **settings.frame_options())
    return TransformedEnv(env, InitTracker())


@dataclass(frozen=True, kw_only=True)
class DMCSettings(EnvSettings):
    """The settings of a DMC or DMC-Subtle env: :class:`~torchrl_r2.envs.EnvSettings` and the camera.

    Args:
        camera_id (int, optional): Camera to render; ``None`` picks
            :func:`default_camera` (0; quadruped 2; fish 3). Defaults to ``None``.

    Examples:
        >>> DMCSettings(camera_id=1).camera_id, DMCSettings().image_size
        (1, 64)
    """

    camera_id: int | None = None


def build_dmc(task: str, settings: DMCSettings) -> TransformedEnv:
    """The :data:`DMC` entry's builder: a dm_control suite pair, as the R2-Dreamer authors' ``envs/dmc.py`` builds it.

    ``suite.load(domain, task, task_kwargs={"random": seed})`` through :func:`dmc_env`:
    :class:`DMCEnv` (action repeat below a single render) and an
    :class:`~torchrl.envs.InitTracker`. dm_control's own time limit is lifted so that
    ``settings.time_limit`` alone decides truncation: 1000 frames are 500 agent steps at
    ``action_repeat=2``. ``env.set_seed(s)`` reseeds the task like ``seed=s`` does.
    Build it with :func:`~torchrl_r2.envs.make_env`.

    Args:
        task (str): ``"<domain>_<task>"`` (:func:`split_dmc_task`): one of
            :data:`DMC_TASKS` or any other dm_control suite pair.
        settings (DMCSettings): Resolved (:meth:`~torchrl_r2.envs.Suite.resolved`).

    Keys written: those of :class:`DMCEnv` plus ``"is_init"`` bool ``(1,)``.

    Raises:
        ValueError: ``task`` is not a dm_control suite pair.
        ImportError: dm_control is not installed (the ``dmc`` extra).

    Examples:
        >>> from torchrl_r2.envs import make_env
        >>> rollout = make_env("walker_walk", from_pixels=False, time_limit=20).rollout(100)
        >>> print(rollout.shape, rollout["observation"].shape, rollout["next", "truncated"][-1])
        torch.Size([10]) torch.Size([10, 24]) tensor([True])
    """
    domain, name = split_dmc_task(task)
    from dm_control import suite

    if domain == "quadruped":
        _alias_numpy_in1d()
    dm_env = suite.load(domain, name, task_kwargs={"random": settings.seed, "time_limit": float("inf")})
    camera_id = default_camera(domain) if settings.camera_id is None else settings.camera_id
    return dmc_env(dm_env, settings, camera_id=camera_id)


#: The DMC suite's entry of :data:`~torchrl_r2.envs.SUITES`: DMC's defaults are written here only.
DMC = register_suite(
    Suite(
        name="dmc",
        title="DeepMind Control",
        build=build_dmc,
        time_limit=1000,
        action_repeat=2,
        tasks=DMC_TASKS,
        accepts=is_dmc_task,
        observation_keys=OBSERVATION_KEYS,
        shadow_map=True,
        settings=DMCSettings,
    )
)
