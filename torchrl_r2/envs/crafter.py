"""Crafter (Hafner 2021) with the R2-Dreamer authors' settings, its 22 achievements and the Crafter score.

The reference builds ``crafter.Env(size=(64, 64), reward=True, seed=seed)``, acts
with ``action_repeat=1`` and cuts episodes at 1000 steps with a ``TimeLimit``
wrapper, although Crafter's own episodes last 10000 steps; an episode is terminal
when ``info["discount"] == 0`` (the player died); achievements are logged per episode
(the authors' ``envs/crafter.py`` and ``configs/env/crafter.yaml``). :class:`CrafterEnv` is that env on the shared
:class:`~torchrl_r2.envs.base.ActionRepeatEnv` loop: 64x64 uint8 frames (Crafter's
own observation, transposed to CHW), 17 ``Categorical`` actions (which
:func:`~torchrl_r2.envs.make_env` turns into one-hot ones), and one bool flag per
achievement (``"achievement_<name>"``), set on the step it is first unlocked in the
episode. Those flags are the suite's ``extras``: an evaluation reports each
achievement's success rate (``achievement_<name>_rate``, the fraction of episodes
that unlocked it) and the Crafter score (:func:`crafter_score`).

Two tasks: ``crafter_reward`` (Crafter's reward: +1 for each achievement first
unlocked in the episode, plus or minus 0.1 per health point gained or lost) and
``crafter_noreward`` (``reward=False``: the reward is always 0, the achievements are
still flagged).

Episode ends. A step is *terminated* when Crafter reports ``discount == 0`` (the
player died) and *truncated* at ``time_limit`` (1000 frames by default, the
reference's) or when Crafter's own episode length (``length``, 10000 steps) ends the
episode with ``discount == 1``, whichever comes first.

Seeding (deviation). Crafter draws world ``k`` of an env (``k = 1, 2, ...``) from the
seed ``hash((seed, k))`` it was built with, and every creature draws from that world's
RNG. One thing escapes the seed: every 10 steps Crafter may despawn a creature of a
chunk, ``creatures[random.randint(0, len(creatures))]``, with the creatures listed
from a ``set``, whose order follows the objects' memory addresses. Two envs with the
same seed and actions then diverge (seed 1 with the actions of
``default_rng(1).integers(17, size=400)``: at step 161 in one process, a death at
step 179 or 183). :class:`CrafterEnv` runs a ``crafter.Env`` subclass that hands each
chunk's objects to Crafter's own balancing sorted by position (one object per cell):
the same uniform choice, made reproducible. So an env's episodes depend only on its
seed and its actions; ``env.set_seed(s)`` builds a fresh env with seed ``s``, whose
episodes are those of an env built with ``seed=s`` (the world counter restarts).

crafter is imported lazily (the ``crafter`` extra); importing it also imports
``gym`` when that is installed, which prints a deprecation banner.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from types import MappingProxyType

import numpy as np
import torch
from torchrl.data import Categorical
from torchrl.envs import InitTracker, TransformedEnv

from torchrl_r2.envs.base import ActionRepeatEnv, FrameStep
from torchrl_r2.envs.requirements import require_extra
from torchrl_r2.envs.suites import EnvSettings, Suite, register_suite

__all__ = [
    "ACHIEVEMENT_FLAGS",
    "CRAFTER",
    "CRAFTER_ACHIEVEMENTS",
    "CRAFTER_TASKS",
    "CrafterEnv",
    "build_crafter",
    "crafter_score",
    "evaluation_crafter_score",
]

CRAFTER_TASKS: tuple[str, ...] = ("crafter_reward", "crafter_noreward")
"""Crafter with its reward (the paper's task) and without it (achievements only)."""

CRAFTER_ACHIEVEMENTS: tuple[str, ...] = (
    "collect_coal",
    "collect_diamond",
    "collect_drink",
    "collect_iron",
    "collect_sapling",
    "collect_stone",
    "collect_wood",
    "defeat_skeleton",
    "defeat_zombie",
    "eat_cow",
    "eat_plant",
    "make_iron_pickaxe",
    "make_iron_sword",
    "make_stone_pickaxe",
    "make_stone_sword",
    "make_wood_pickaxe",
    "make_wood_sword",
    "place_furnace",
    "place_plant",
    "place_stone",
    "place_table",
    "wake_up",
)
"""The 22 achievements, in the order of ``crafter.constants.achievements``."""

ACHIEVEMENT_FLAGS: tuple[str, ...] = tuple(f"achievement_{name}" for name in CRAFTER_ACHIEVEMENTS)
"""The env's per-step flag keys, one per achievement (``"achievement_collect_wood"``, ...)."""

_CRAFTER_LENGTH = 10000  # Crafter's own episode length (crafter.Env's default)
_MIN_IMAGE_SIZE = 18  # Crafter draws 9 x 9 cells; below 2 pixels per cell its textures fail to resize


def crafter_score(success_rates: Sequence[float]) -> float:
    """The Crafter score: the geometric mean of the achievements' success rates, offset by 1.

    ``S = exp(mean_i ln(1 + s_i)) - 1`` with ``s_i`` the success rate of achievement
    ``i`` in percent (Hafner 2021, "Benchmarking the Spectrum of Agent Capabilities",
    Eq. 1). It lies in ``[0, 100]``; the offset makes an achievement that is never
    unlocked count as 0 instead of sending the score to 0. Computed in float64.

    Args:
        success_rates (sequence of float): One rate per achievement, in percent
            (``0 .. 100``), usually the 22 of :data:`CRAFTER_ACHIEVEMENTS`.

    Returns:
        float: the score, in percent.

    Raises:
        ValueError: no rates, or a rate outside ``[0, 100]`` (NaN included).

    Examples:
        >>> crafter_score([0.0, 0.0]), round(crafter_score([100.0, 100.0]), 6)
        (0.0, 100.0)
        >>> round(crafter_score([3.0, 0.0]), 4)  # sqrt(4 * 1) - 1
        1.0
    """
    rates = np.asarray(success_rates, dtype=np.float64)
    if rates.ndim != 1 or rates.size == 0:
        raise ValueError(f"crafter_score needs a 1-d sequence of success rates; got shape {rates.shape}.")
    if not ((rates >= 0) & (rates <= 100)).all():
        raise ValueError(f"success rates must be percentages in [0, 100]; got {rates.tolist()}.")
    return float(math.exp(np.log1p(rates).mean()) - 1.0)


def evaluation_crafter_score(result: Mapping[str, float]) -> float:
    """:func:`crafter_score` of an evaluation's ``achievement_<name>_rate`` entries (fractions of episodes).

    The Crafter suite's ``metrics`` entry ``"crafter_score"``: the Trainer logs it as
    ``eval/crafter_score``. Hafner (2021) takes the success rates over all of an
    agent's training episodes; here they are those of the evaluation episodes.

    Args:
        result (Mapping[str, float]): An evaluation's record, with the 22
            ``"achievement_<name>_rate"`` entries in ``[0, 1]``.

    Raises:
        KeyError: an achievement's rate is missing (the message names the key).

    Examples:
        >>> rates = {f"{flag}_rate": 0.0 for flag in ACHIEVEMENT_FLAGS}
        >>> rates["achievement_collect_wood_rate"] = 1.0
        >>> round(evaluation_crafter_score(rates), 4)  # exp(ln(101) / 22) - 1
        0.2334
    """
    missing = [f"{flag}_rate" for flag in ACHIEVEMENT_FLAGS if f"{flag}_rate" not in result]
    if missing:
        raise KeyError(f"the Crafter score needs every achievement's rate; {missing[0]!r} is missing.")
    return crafter_score([100.0 * result[f"{flag}_rate"] for flag in ACHIEVEMENT_FLAGS])


@functools.cache
def _reproducible_crafter() -> type:
    """``crafter.Env`` with a despawn choice that does not depend on memory addresses (module docstring)."""
    import crafter

    class ReproducibleCrafter(crafter.Env):
        def _balance_chunk(self, chunk, objs):
            # Crafter's one overridable step between the chunk's set and its random
            # choice: sorted by position (a cell holds one object), the order is the seed's.
            super()._balance_chunk(chunk, sorted(objs, key=lambda obj: tuple(obj.pos)))

    return ReproducibleCrafter


class CrafterEnv(ActionRepeatEnv):
    """TorchRL env around ``crafter.Env``: 64x64 frames, 17 index actions, one flag per achievement.

    The :class:`~torchrl_r2.envs.base.ActionRepeatEnv` loop with Crafter's frame as
    the observation (no extra render: Crafter draws it in each step). See the module
    docstring for the tasks, the episode ends and the seeding.

    Args:
        reward (bool, optional): Crafter's reward (``True``) or 0 on every step.
            Defaults to ``True``.
        image_size (int, optional): Square frame size (Crafter's ``size``), at
            least 18. Defaults to ``64``.
        action_repeat (int, optional): Crafter steps per agent step. Defaults to
            ``None``: the :data:`CRAFTER` entry's.
        time_limit (int, optional): Episode length in frames. Defaults to ``None``: the
            :data:`CRAFTER` entry's.
        seed (int, optional): Crafter's world seed. Defaults to ``0``.
        length (int, optional): Crafter's own episode length; its end is a
            truncation. Defaults to ``10000`` (Crafter's).
        device (torch.device or str, optional): Output device. Defaults to ``"cpu"``.

    Raises:
        ValueError: ``image_size`` below 18, a non-positive ``length``, or settings
            :class:`~torchrl_r2.envs.base.ActionRepeatEnv` refuses.

    Keys written (reset and step): ``"pixels"`` uint8 ``(3, image_size, image_size)``,
    each of :data:`ACHIEVEMENT_FLAGS` bool ``(1,)`` (set on the step that first
    unlocks it in the episode, ``False`` at reset), ``"done"``, ``"terminated"``,
    ``"truncated"`` bool ``(1,)``; step also writes ``"reward"`` float32 ``(1,)``.
    Step reads ``"action"``, an int64 index in ``[0, 17)``.

    Examples:
        >>> env = CrafterEnv(time_limit=3)
        >>> rollout = env.rollout(10)
        >>> print(rollout["next", "pixels"].shape, rollout["next", "truncated"][-1], env.action_spec.n)
        torch.Size([3, 3, 64, 64]) tensor([True]) 17
    """

    def __init__(
        self,
        *,
        reward: bool = True,
        image_size: int = EnvSettings.image_size,
        action_repeat: int | None = None,
        time_limit: int | None = None,
        seed: int = 0,
        length: int = _CRAFTER_LENGTH,
        device: torch.device | str = "cpu",
    ):
        require_extra("crafter", "crafter", "torchrl_r2.envs.crafter needs crafter 1.8.3")
        if isinstance(image_size, int) and image_size < _MIN_IMAGE_SIZE:
            raise ValueError(
                f"image_size must be >= {_MIN_IMAGE_SIZE} for Crafter (9 x 9 cells of at least 2 pixels), "
                f"got {image_size}."
            )
        if isinstance(length, bool) or not isinstance(length, int) or length < 1:
            raise ValueError(f"length (Crafter's own episode length) must be a positive int, got {length!r}.")
        super().__init__(
            **CRAFTER.episode(action_repeat, time_limit), from_pixels=True, image_size=image_size, device=device
        )
        self.reward = reward
        self.length = length
        self._env = self._make_crafter(seed)
        self._frame: np.ndarray | None = None
        self._unlocked: set[str] = set()
        self._make_specs(Categorical(self._env.action_space.n, dtype=torch.int64), flag_keys=ACHIEVEMENT_FLAGS)

    def _make_crafter(self, seed: int):
        size = (self.image_size, self.image_size)
        return _reproducible_crafter()(size=size, reward=self.reward, length=self.length, seed=seed)

    @property
    def crafter_env(self):
        """The wrapped ``crafter.Env`` subclass (its player, world and ``action_names``)."""
        return self._env

    def render(self) -> np.ndarray:
        """The current frame as the agent sees it: uint8 ``(image_size, image_size, 3)``, Crafter's observation."""
        return self._frame

    def _observe(self) -> torch.Tensor:
        # (H, W, 3) -> (3, H, W), contiguous copy
        return torch.from_numpy(np.ascontiguousarray(self._frame.transpose(2, 0, 1)))

    def _reset_frame(self) -> None:
        self._frame = self._env.reset()
        self._unlocked = set()

    def _prepare_action(self, action: np.ndarray) -> int:
        return int(action)

    def _frame_step(self, action: int) -> FrameStep:
        self._frame, reward, done, info = self._env.step(action)
        unlocked = {name for name, count in info["achievements"].items() if count > 0} - self._unlocked
        self._unlocked |= unlocked
        terminated = info["discount"] == 0
        flags = {f"achievement_{name}": True for name in unlocked}
        return FrameStep(reward, terminated=terminated, truncated=bool(done) and not terminated, flags=flags)

    def seed_env(self, seed: int | None) -> None:
        if seed is not None:
            self._env = self._make_crafter(seed)


def build_crafter(task: str, settings: EnvSettings) -> TransformedEnv:
    """The :data:`CRAFTER` entry's builder: a Crafter task as the R2-Dreamer authors' ``envs/crafter.py``
    builds it.

    :class:`CrafterEnv` (``reward`` from the task name) with an
    :class:`~torchrl.envs.InitTracker`. Its actions are indices;
    :func:`~torchrl_r2.envs.make_env`, which builds it, adds the one-hot conversion.

    Args:
        task (str): ``"crafter_reward"`` or ``"crafter_noreward"``.
        settings (EnvSettings): Resolved (:meth:`~torchrl_r2.envs.Suite.resolved`); its
            ``seed`` is Crafter's world seed.

    Keys written: those of :class:`CrafterEnv` plus ``"is_init"`` bool ``(1,)``.

    Raises:
        ValueError: ``task`` is not a Crafter task, or ``from_pixels=False``.
        ImportError: crafter is not installed (the ``crafter`` extra).

    Examples:
        >>> from torchrl_r2.envs import make_env
        >>> rollout = make_env("crafter_noreward", seed=1, time_limit=5).rollout(10)
        >>> rollout.shape, rollout["next", "reward"].abs().sum().item()
        (torch.Size([5]), 0.0)
        >>> env = build_crafter("crafter_reward", CRAFTER.resolved(EnvSettings()))
        >>> env.base_env.reward, env.base_env.max_agent_steps == CRAFTER.time_limit // CRAFTER.action_repeat
        (True, True)
    """
    if task not in CRAFTER_TASKS:
        raise ValueError(f"task must be one of the Crafter tasks {CRAFTER_TASKS}; got {task!r}.")
    if not settings.from_pixels:
        raise ValueError(f"Crafter ({task!r}) has no state vector; use from_pixels=True.")
    env = CrafterEnv(reward=task == "crafter_reward", seed=settings.seed, **settings.frame_options())
    return TransformedEnv(env, InitTracker())


#: Crafter's entry of :data:`~torchrl_r2.envs.SUITES`: its defaults are written here only.
CRAFTER = register_suite(
    Suite(
        name="crafter",
        title="Crafter",
        build=build_crafter,
        time_limit=1000,
        action_repeat=1,
        tasks=CRAFTER_TASKS,
        extras=MappingProxyType(
            {flag: f"unlocked_{name}" for flag, name in zip(ACHIEVEMENT_FLAGS, CRAFTER_ACHIEVEMENTS)}
        ),
        metrics=MappingProxyType({"crafter_score": evaluation_crafter_score}),
    )
)
