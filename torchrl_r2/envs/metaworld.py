"""Meta-World MT1 environments with the action repeat below one render per agent step.

R2-Dreamer evaluates on the 50 Meta-World MT1 tasks with ``action_repeat=2``, 64x64
frames from the ``corner2`` camera, 500-frame episodes and the success rate as the
metric (the authors' ``envs/metaworld.py`` and ``configs/env/metaworld.yaml``). TorchRL has no
Meta-World wrapper; :class:`MetaWorldEnv` emits the same keys and specs as
:class:`~torchrl_r2.envs.dmc.DMCEnv` plus ``"success"``.

Rendering. Meta-World's scene has about 68k mesh faces, a 4096x4096 shadow map and
4x MSAA, so on a CPU (Mesa llvmpipe) the frame is the whole cost of a step (physics
runs at about 2,700 frames/s). The reference renders through gymnasium's
``MujocoRenderer``, which also reads back a depth buffer it throws away. We render
with :class:`~torchrl_r2.envs.renderer.FrameRenderer` on the same model, camera and
visual settings (RGB read-back only) and with MuJoCo's planar-reflection pass off: the only
reflective plane is the floor, and its reflection never shows in ``corner2``. The
frames are pixel-identical to the reference's (all 50 tasks checked by
``benchmarks/bench_env.py --frame-check all``; also ``tests/envs/test_metaworld.py``).
That saves only about 10% of the render's CPU time: the 4096x4096 shadow pass is
most of it, and we found no setting that keeps the image identical and shrinks it
(leaving the floor out would save about a quarter, but it shows at the frame's edges).
``shadow_size`` trades exactness for speed (2048: about 1.5x fewer CPU seconds per
agent step, shadow edges move on about 1% of the pixels by up to 34/255); no MSAA or no
shadows change a quarter to two thirds of the pixels. Measurements:
``benchmarks/RESULTS.md`` (``bench_env.py --task assembly-v3 --render-variants 10``).

Seeding (deviation). The reference re-draws object and goal positions at every reset
from NumPy's global RNG. Here each env draws them from its own generator, seeded by
``seed`` (and by ``env.set_seed``), so envs in one process are independent and
reproducible. The positions follow the same distribution.

metaworld is imported lazily: import torchrl/tensordict before it in every process
(docs/training.md, "Headless rendering and import order").
"""

from __future__ import annotations

import os
from types import MappingProxyType

import numpy as np
import torch
from torchrl.data import Bounded
from torchrl.envs import InitTracker, TransformedEnv

from torchrl_r2.envs.base import ActionRepeatEnv, FrameStep
from torchrl_r2.envs.renderer import FrameRenderer
from torchrl_r2.envs.requirements import require_extra
from torchrl_r2.envs.suites import OBSERVATION_KEYS, EnvSettings, Suite, register_suite
from torchrl_r2.validation import check_env_settings

os.environ.setdefault("MUJOCO_GL", "egl")

__all__ = [
    "METAWORLD",
    "METAWORLD_TASKS",
    "MetaWorldEnv",
    "build_metaworld",
    "is_metaworld_task",
    "metaworld_task_name",
]

METAWORLD_TASKS: tuple[str, ...] = (
    "assembly-v3",
    "basketball-v3",
    "bin-picking-v3",
    "box-close-v3",
    "button-press-topdown-v3",
    "button-press-topdown-wall-v3",
    "button-press-v3",
    "button-press-wall-v3",
    "coffee-button-v3",
    "coffee-pull-v3",
    "coffee-push-v3",
    "dial-turn-v3",
    "disassemble-v3",
    "door-close-v3",
    "door-lock-v3",
    "door-open-v3",
    "door-unlock-v3",
    "hand-insert-v3",
    "drawer-close-v3",
    "drawer-open-v3",
    "faucet-open-v3",
    "faucet-close-v3",
    "hammer-v3",
    "handle-press-side-v3",
    "handle-press-v3",
    "handle-pull-side-v3",
    "handle-pull-v3",
    "lever-pull-v3",
    "pick-place-wall-v3",
    "pick-out-of-hole-v3",
    "pick-place-v3",
    "plate-slide-v3",
    "plate-slide-side-v3",
    "plate-slide-back-v3",
    "plate-slide-back-side-v3",
    "peg-insert-side-v3",
    "peg-unplug-side-v3",
    "soccer-v3",
    "stick-push-v3",
    "stick-pull-v3",
    "push-v3",
    "push-wall-v3",
    "push-back-v3",
    "reach-v3",
    "reach-wall-v3",
    "shelf-place-v3",
    "sweep-into-v3",
    "sweep-v3",
    "window-open-v3",
    "window-close-v3",
)
"""The 50 Meta-World MT1 tasks of the paper, in the order of the reference's ``runs/metaworld.sh``."""

# The reference moves the ``corner2`` camera here (its frames are then flipped vertically).
_CORNER2_POSITION = (0.75, 0.075, 0.7)


def metaworld_task_name(task: str) -> str:
    """Returns the MT1 name (``"assembly-v3"``) for ``"assembly-v3"`` or ``"assembly"``.

    Args:
        task (str): a Meta-World task, with or without the ``-v3`` suffix.

    Returns:
        str: the name in :data:`METAWORLD_TASKS`.

    Raises:
        ValueError: not one of the 50 MT1 tasks; the message lists them.

    Examples:
        >>> metaworld_task_name("assembly"), metaworld_task_name("door-open-v3")
        ('assembly-v3', 'door-open-v3')
    """
    name = task if task.endswith("-v3") else f"{task}-v3"
    if name not in METAWORLD_TASKS:
        raise ValueError(
            f"task must be a Meta-World MT1 task such as 'assembly-v3' (or 'assembly'); "
            f"got {task!r}. The tasks are: {', '.join(METAWORLD_TASKS)}."
        )
    return name


def is_metaworld_task(task: str) -> bool:
    """Whether ``task`` names a Meta-World MT1 task (``"assembly-v3"`` or ``"assembly"``).

    The Meta-World suite's predicate in :data:`~torchrl_r2.envs.SUITES`. DMC names
    are ``"<domain>_<task>"``; no MT1 name contains an underscore, so the two
    suites never overlap.

    Args:
        task (str): a task name.

    Returns:
        bool: ``True`` for one of :data:`METAWORLD_TASKS`, with or without ``-v3``.

    Examples:
        >>> is_metaworld_task("reach"), is_metaworld_task("reach-v3"), is_metaworld_task("reacher_easy")
        (True, True, False)
    """
    try:
        metaworld_task_name(task)
    except ValueError:
        return False
    return True


def _redraw_positions_at_reset(env) -> None:
    """Make ``env`` draw new object and goal positions at every reset, from its own seeded RNG.

    ``set_task`` freezes them (Meta-World's ``_freeze_rand_vec``), and Meta-World
    has no public switch back: its own factories (``metaworld.MT1`` benchmarks'
    ``env_dict`` and ``metaworld.make_mt_envs``) assign the attribute directly, as
    this one place does. ``seeded_rand_vec`` (public) makes the draws come from
    ``env.np_random``, which ``env.seed`` seeds.
    """
    env._freeze_rand_vec = False
    env.seeded_rand_vec = True


class MetaWorldEnv(ActionRepeatEnv):
    """TorchRL env around a Meta-World (``SawyerXYZEnv``) task, one render per agent step.

    The :class:`~torchrl_r2.envs.base.ActionRepeatEnv` loop: each :meth:`step`
    applies the action ``action_repeat`` times, sums the rewards and ORs the
    per-frame ``info["success"]`` flags (stopping early if Meta-World ends the
    episode), then renders one frame. The episode is truncated after
    ``time_limit // action_repeat`` agent steps; Meta-World's own limit
    (``max_path_length``, 500 frames) is raised to ``time_limit`` so that
    ``time_limit`` alone decides, as in :class:`~torchrl_r2.envs.dmc.DMCEnv`.
    Meta-World never terminates an episode, and a success does not end it either
    (the reference keeps it running "to allow bootstrapping"): ``"success"`` is the
    per-step flag, and an episode counts as a success if it is set at any step.

    Args:
        env (metaworld.SawyerXYZEnv): the task env, with its task set (see
            :func:`build_metaworld`). It is stepped with the gymnasium API.
        from_pixels (bool, optional): emit ``"pixels"`` (rendered) instead of
            ``"observation"`` (Meta-World's 39-d state, never rendered). Defaults to ``True``.
        image_size (int, optional): square frame size. Defaults to ``64``.
        action_repeat (int, optional): Meta-World steps per agent step. Defaults to
            ``None``: the :data:`METAWORLD` entry's.
        camera (str, optional): camera rendered in pixel mode. ``"corner2"`` is moved
            to ``(0.75, 0.075, 0.7)`` and its frames are flipped vertically, as the
            reference does. Defaults to ``"corner2"``.
        time_limit (int, optional): episode length in frames. Defaults to ``None``:
            the :data:`METAWORLD` entry's.
        device (torch.device or str, optional): output device. Defaults to ``"cpu"``.
        shadow_size (int, optional): shadow-map size in texels; ``None`` keeps the
            model's 4096, whose frames are identical to the reference's. Smaller is
            faster on a CPU and moves shadow edges (2048: about 1.5x fewer CPU
            seconds per step, about 1% of the pixels change). Defaults to ``None``.

    Keys written (reset and step): ``"pixels"`` uint8 ``(3, image_size, image_size)``
    or ``"observation"`` float32 ``(39,)``, ``"success"`` bool ``(1,)`` (``False`` at
    reset), ``"done"``, ``"terminated"``, ``"truncated"`` bool ``(1,)``; step also
    writes ``"reward"`` float32 ``(1,)``. Step reads ``"action"`` float32 ``(4,)``
    in ``[-1, 1]``.

    Examples:
        >>> import metaworld
        >>> mt1 = metaworld.MT1("reach-v3", seed=0)
        >>> task_env = mt1.train_classes["reach-v3"]()
        >>> task_env.set_task(mt1.train_tasks[0])
        >>> env = MetaWorldEnv(task_env, from_pixels=False)
        >>> td = env.rand_step(env.reset())
        >>> print(td["observation"].shape, td["next", "success"].dtype)
        torch.Size([39]) torch.bool
        >>> env.close()
    """

    def __init__(
        self,
        env,
        *,
        from_pixels: bool = True,
        image_size: int = EnvSettings.image_size,
        action_repeat: int | None = None,
        camera: str = "corner2",
        time_limit: int | None = None,
        device: torch.device | str = "cpu",
        shadow_size: int | None = None,
    ):
        episode = METAWORLD.episode(action_repeat, time_limit)
        if shadow_size is not None:
            check_env_settings(image_size, **episode, shadow_size=shadow_size)
        super().__init__(**episode, from_pixels=from_pixels, image_size=image_size, device=device)
        self._env = env
        self.camera = camera
        self._state = None
        env.max_path_length = episode["time_limit"]
        _redraw_positions_at_reset(env)
        self._renderer = self._make_renderer(shadow_size) if from_pixels else None
        action = Bounded(-1.0, 1.0, shape=env.action_space.shape, dtype=torch.float32)
        self._make_specs(action, int(np.prod(env.observation_space.shape)), flag_keys=("success",))

    def _make_renderer(self, shadow_size: int | None) -> FrameRenderer:
        import mujoco

        model = self._env.model
        camera_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, self.camera)
        if camera_id < 0:
            cameras = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]
            raise ValueError(f"camera must be one of the model's cameras {cameras}; got {self.camera!r}.")
        if self.camera == "corner2":
            model.cam_pos[camera_id] = _CORNER2_POSITION
        # Planar reflections off: only the floor reflects, and that never shows (module docstring).
        return FrameRenderer(model, self.image_size, camera_id, shadow_size=shadow_size, reflections=False)

    @property
    def task_env(self):
        """The wrapped Meta-World env (``model``/``data`` for videos, task attributes)."""
        return self._env

    def render(self) -> np.ndarray:
        """Renders the current state as the agent sees it.

        Returns:
            np.ndarray: uint8 ``(image_size, image_size, 3)``, a view of a buffer
            that the next render overwrites.
        """
        frame = self._renderer.render(self._env.data)
        # OpenGL reads the bottom row first. gymnasium flips that to top-down and the
        # reference flips corner2's frames once more, so corner2 keeps OpenGL's order.
        return frame if self.camera == "corner2" else frame[::-1]

    def _observe(self) -> torch.Tensor:
        if self.from_pixels:
            # (H, W, 3) -> (3, H, W), contiguous copy
            return torch.from_numpy(np.ascontiguousarray(self.render().transpose(2, 0, 1)))
        return torch.from_numpy(np.asarray(self._state, dtype=np.float32).ravel())

    def _reset_frame(self) -> None:
        self._state, _ = self._env.reset()

    def _frame_step(self, action: np.ndarray) -> FrameStep:
        self._state, reward, terminated, truncated, info = self._env.step(action)
        return FrameStep(reward, bool(terminated), bool(truncated), {"success": bool(info["success"])})

    def seed_env(self, seed: int | None) -> None:
        if seed is not None:
            self._env.seed(seed)

    def close(self, *, raise_if_closed: bool = True) -> None:
        """Frees the renderer's GL context and closes the Meta-World env."""
        if getattr(self, "_renderer", None) is not None:
            self._renderer.close()
            self._renderer = None
        self._env.close()
        super().close(raise_if_closed=raise_if_closed)


def build_metaworld(task: str, settings: EnvSettings) -> TransformedEnv:
    """The :data:`METAWORLD` entry's builder: a Meta-World MT1 task as the R2-Dreamer authors'
    ``envs/metaworld.py`` builds it.

    ``metaworld.MT1(name, seed)``, its task class with ``set_task(train_tasks[0])``,
    then object and goal positions re-drawn at every reset (the reference's
    ``_freeze_rand_vec = False``), wrapped in :class:`MetaWorldEnv` (``corner2``
    camera, action repeat below a single render) and an
    :class:`~torchrl.envs.InitTracker`. ``env.set_seed(s)`` reseeds the positions like
    ``seed=s``. Build it with :func:`~torchrl_r2.envs.make_env`.

    Args:
        task (str): One of :data:`METAWORLD_TASKS`, with or without ``-v3``
            (``"assembly-v3"`` or ``"assembly"``).
        settings (EnvSettings): Resolved (:meth:`~torchrl_r2.envs.Suite.resolved`); its
            ``seed`` seeds the task's positions, its ``shadow_size`` is :class:`MetaWorldEnv`'s.

    Keys written: those of :class:`MetaWorldEnv` plus ``"is_init"`` bool ``(1,)``.

    Raises:
        ValueError: ``task`` is not an MT1 task.
        ImportError: metaworld is not installed (the ``metaworld`` extra).

    Examples:
        >>> from torchrl_r2.envs import make_env
        >>> env = make_env("reach", from_pixels=False, time_limit=20)
        >>> rollout = env.rollout(100)
        >>> print(rollout.shape, rollout["next", "success"].shape, rollout["next", "truncated"][-1])
        torch.Size([10]) torch.Size([10, 1]) tensor([True])
        >>> env.close()
        >>> env = build_metaworld("reach", METAWORLD.resolved(EnvSettings(from_pixels=False)))
        >>> env.base_env.max_agent_steps == METAWORLD.time_limit // METAWORLD.action_repeat
        True
        >>> env.close()
    """
    name = metaworld_task_name(task)
    require_extra("metaworld", "metaworld", "torchrl_r2.envs.metaworld needs metaworld 3.1.1 (mujoco 3.3.0)")
    import metaworld

    benchmark = metaworld.MT1(name, seed=settings.seed)
    task_env = benchmark.train_classes[name]()
    task_env.set_task(benchmark.train_tasks[0])
    task_env.seed(settings.seed)
    env = MetaWorldEnv(
        task_env, from_pixels=settings.from_pixels, shadow_size=settings.shadow_size, **settings.frame_options()
    )
    return TransformedEnv(env, InitTracker())


#: Meta-World MT1's entry of :data:`~torchrl_r2.envs.SUITES`: its defaults are written here only.
METAWORLD = register_suite(
    Suite(
        name="metaworld",
        title="Meta-World MT1",
        build=build_metaworld,
        time_limit=500,
        action_repeat=2,
        tasks=METAWORLD_TASKS,
        accepts=is_metaworld_task,
        observation_keys=OBSERVATION_KEYS,
        extras=MappingProxyType({"success": "successes"}),
        shadow_map=True,
    )
)
