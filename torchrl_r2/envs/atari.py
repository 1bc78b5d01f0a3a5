"""Atari 100k games on the Arcade Learning Environment, with the R2-Dreamer authors' settings.

R2-Dreamer runs the 26 Atari 100k games (``env=atari100k``) through
``ale_py.ALEInterface`` directly (the authors' ``envs/atari.py``), with DreamerV3's
settings: an action repeat of 4 with a max-pool over the screens of the last two
frames of each repeat, 64x64 RGB frames resized with PIL's bilinear filter, up to 30
no-op frames at each reset, no sticky actions, the minimal action set, lives unused
(losing a life does not end the episode), no reward clipping and a 108,000-frame
(30 minutes of play) time limit. The game's own end (``ale.game_over()``) is a
terminal state. :class:`AtariEnv` is that env as an
:class:`~torchrl_r2.envs.base.ActionRepeatEnv`: the screen is read (and resized)
only where it is used, on the last two frames of an agent step.

Names. A task is ``"atari_<game>"`` (``"atari_pong"``, ``"atari_ms_pacman"``), the
game being an ALE ROM id; the prefix keeps them apart from DMC's ``"<domain>_<task>"``
pairs and Meta-World's names. :data:`ATARI100K_TASKS` lists the 26 games of the
benchmark; any other ROM that ships with ale-py is accepted too (:func:`is_atari_task`).

Seeding. The number of no-ops at each reset is drawn from the env's own NumPy
generator, seeded by ``seed`` and by ``env.set_seed``. Without sticky actions the
emulator itself is deterministic, so that draw is the episode's only randomness
(ALE's own ``random_seed`` is set from ``seed`` too, at construction).

ale_py is imported lazily (the ``atari`` extra).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torchrl.data import Categorical
from torchrl.envs import InitTracker, TransformedEnv

from torchrl_r2.envs.base import ActionRepeatEnv, FrameStep
from torchrl_r2.envs.requirements import require_extra
from torchrl_r2.envs.suites import EnvSettings, Suite, register_suite

__all__ = [
    "ATARI",
    "ATARI100K_TASKS",
    "AtariEnv",
    "AtariSettings",
    "NOOP_MAX",
    "atari_game",
    "build_atari",
    "is_atari_task",
]

ATARI100K_TASKS: tuple[str, ...] = tuple(
    f"atari_{game}"
    for game in (
        "alien",
        "amidar",
        "assault",
        "asterix",
        "bank_heist",
        "battle_zone",
        "boxing",
        "breakout",
        "chopper_command",
        "crazy_climber",
        "demon_attack",
        "freeway",
        "frostbite",
        "gopher",
        "hero",
        "jamesbond",
        "kangaroo",
        "krull",
        "kung_fu_master",
        "ms_pacman",
        "pong",
        "private_eye",
        "qbert",
        "road_runner",
        "seaquest",
        "up_n_down",
    )
)
"""The 26 games of the Atari 100k benchmark, as ``"atari_<ALE ROM id>"``, in alphabetical order."""

_PREFIX = "atari_"
#: Frames at the end of each agent step whose screens are max-pooled (DreamerV3's ``pooling=2``).
POOLED_FRAMES = 2
#: Most no-op frames at a reset (DreamerV3's and the reference's ``noops=30``).
NOOP_MAX = 30


def _require_ale() -> None:
    require_extra("ale_py", "atari", "torchrl_r2.envs.atari needs ale-py 0.12.1 (its ROMs included) and pillow")


def atari_game(task: str) -> str:
    """The ALE ROM id of an ``"atari_<game>"`` task (``"atari_ms_pacman"`` -> ``"ms_pacman"``).

    Args:
        task (str): ``"atari_"`` followed by a ROM id that ships with ale-py.

    Returns:
        str: the ROM id, for ``ale_py.roms.get_rom_path``.

    Raises:
        ValueError: no ``"atari_"`` prefix, or no such ROM; the message lists
            :data:`ATARI100K_TASKS`.
        ImportError: ale-py is not installed (the ``atari`` extra).

    Examples:
        >>> atari_game("atari_pong"), atari_game("atari_ms_pacman")
        ('pong', 'ms_pacman')
    """
    if not isinstance(task, str) or not task.startswith(_PREFIX):
        raise ValueError(
            f"an Atari task is 'atari_<game>' (e.g. 'atari_pong'); got {task!r}. "
            f"The Atari 100k games are: {', '.join(ATARI100K_TASKS)}."
        )
    game = task[len(_PREFIX) :]
    if task in ATARI100K_TASKS:
        return game
    _require_ale()
    from ale_py import roms

    if game not in roms.get_all_rom_ids():
        raise ValueError(
            f"task {task!r}: ale-py has no ROM {game!r}. The Atari 100k games are: {', '.join(ATARI100K_TASKS)}."
        )
    return game


def is_atari_task(task: str) -> bool:
    """Whether ``task`` is ``"atari_<game>"`` for a ROM that ships with ale-py.

    The Atari suite's predicate in :data:`~torchrl_r2.envs.SUITES`, beyond
    :data:`ATARI100K_TASKS`. No dm_control domain is called ``atari``, and Meta-World
    names have no underscore, so the suites stay disjoint.

    Args:
        task (str): a task name.

    Returns:
        bool: ``True`` for an ``"atari_"`` name of an installed ROM; ``False``
        otherwise, and for every name without ale-py (other than the listed ones).

    Examples:
        >>> is_atari_task("atari_space_invaders"), is_atari_task("atari_nope"), is_atari_task("pong")
        (True, False, False)
    """
    if not isinstance(task, str) or not task.startswith(_PREFIX):
        return False
    try:
        atari_game(task)
    except (ValueError, ImportError):
        return False
    return True


class AtariEnv(ActionRepeatEnv):
    """TorchRL env over ``ale_py.ALEInterface``: one Atari game with DreamerV3's Atari settings.

    Each :meth:`step` applies the minimal-action-set action ``action_repeat`` times
    (no sticky actions), sums the raw rewards (no clipping) and observes the
    pixel-wise maximum of the screens of the last two frames, resized to
    ``image_size`` with PIL's bilinear filter. The screen is read only on those two
    frames. When the game ends inside the repeat, the step stops there and observes
    the screens of this step's frames played among the last two (the final screen
    alone if it ended earlier; DreamerV3's wrapper pools the last two screens it
    read, which may then be the previous step's). Game over is ``"terminated"``;
    losing a life is not an episode end (lives are not observed). The episode is
    truncated after ``time_limit // action_repeat`` agent steps. Each reset restarts
    the game and plays a number of no-op frames drawn uniformly from
    ``0 .. noop_max`` (both included), restarting the game if it ends during them;
    those frames do not count towards the time limit. Pixels only: there is no
    state vector.

    Args:
        game (str): An ALE ROM id, e.g. ``"pong"`` (see :func:`atari_game`).
        image_size (int, optional): Square frame size. Defaults to ``64``.
        action_repeat (int, optional): Emulator frames per agent step. Defaults to
            ``None``: the :data:`ATARI` entry's.
        noop_max (int, optional): Most no-op frames at a reset. Defaults to :data:`NOOP_MAX`.
        time_limit (int, optional): Episode length in frames. Defaults to ``None``: the
            :data:`ATARI` entry's.
        seed (int, optional): Seed of the no-op draws (and of ALE's ``random_seed``).
            Defaults to ``0``.
        device (torch.device or str, optional): Output device. Defaults to ``"cpu"``.

    Keys written (reset and step): ``"pixels"`` uint8 ``(3, image_size, image_size)``,
    ``"done"``, ``"terminated"``, ``"truncated"`` bool ``(1,)``; step also writes
    ``"reward"`` float32 ``(1,)``. Step reads ``"action"``, an int64 index ``()`` into
    the game's minimal action set (``Categorical``; :func:`~torchrl_r2.envs.make_env`
    turns it into a one-hot action).

    Raises:
        ValueError: a bad ``noop_max``, or an unknown ROM.
        ImportError: ale-py or pillow is not installed (the ``atari`` extra).

    Examples:
        >>> env = AtariEnv("pong", time_limit=400)
        >>> env.action_spec.n, env.noop_max, env.base_action_names()[:2]
        (6, 30, ['NOOP', 'FIRE'])
        >>> rollout = env.rollout(200)
        >>> print(rollout["pixels"].shape, rollout["next", "truncated"][-1])
        torch.Size([100, 3, 64, 64]) tensor([True])
    """

    def __init__(
        self,
        game: str,
        *,
        image_size: int = EnvSettings.image_size,
        action_repeat: int | None = None,
        noop_max: int = NOOP_MAX,
        time_limit: int | None = None,
        seed: int = 0,
        device: torch.device | str = "cpu",
    ):
        if isinstance(noop_max, bool) or not isinstance(noop_max, int) or noop_max < 0:
            raise ValueError(f"noop_max must be an int >= 0 (no-op frames at a reset), got {noop_max!r}.")
        super().__init__(
            **ATARI.episode(action_repeat, time_limit), from_pixels=True, image_size=image_size, device=device
        )
        _require_ale()
        from ale_py import ALEInterface, LoggerMode, roms

        if game not in roms.get_all_rom_ids():
            raise ValueError(f"game must be an ALE ROM id such as 'pong'; ale-py has no ROM {game!r}.")
        ALEInterface.setLoggerMode(LoggerMode.Error)
        self.game = game
        self.noop_max = noop_max
        self._ale = ALEInterface()
        self._ale.setInt("random_seed", int(seed) % 2**31)
        self._ale.setFloat("repeat_action_probability", 0.0)  # ALE's default is 0.25
        self._ale.setInt("frame_skip", 1)
        self._ale.setInt("max_num_frames_per_episode", 0)  # the time limit is ours
        self._ale.loadROM(roms.get_rom_path(game))
        self._action_set = list(self._ale.getMinimalActionSet())
        height, width = self._ale.getScreenDims()
        self._screens = np.zeros((POOLED_FRAMES, height, width, 3), dtype=np.uint8)
        self._pooled = np.zeros((height, width, 3), dtype=np.uint8)
        self._grabbed = 0  # screens read in the current agent step (or reset)
        self._frame = 0  # frames played in the current agent step
        self._rng = np.random.default_rng(seed)
        #: No-op frames played at the last reset.
        self.noops = 0
        self._make_specs(Categorical(len(self._action_set), dtype=torch.int64))

    @property
    def ale(self):
        """The ``ale_py.ALEInterface`` (lives, RAM, raw screens)."""
        return self._ale

    def base_action_names(self) -> list[str]:
        """The names of the minimal action set, in the order of the action indices (``["NOOP", "FIRE", ...]``)."""
        return [action.name for action in self._action_set]

    # ------------------------------------------------------------ ActionRepeatEnv's part
    def _grab(self) -> None:
        self._ale.getScreenRGB(self._screens[self._grabbed % POOLED_FRAMES])
        self._grabbed += 1

    def _reset_frame(self) -> None:
        from ale_py import Action

        self._ale.reset_game()
        self.noops = int(self._rng.integers(0, self.noop_max + 1))
        for _ in range(self.noops):
            self._ale.act(Action.NOOP)
            if self._ale.game_over():
                self._ale.reset_game()
        self._grabbed = 0
        self._grab()

    def _prepare_action(self, action: np.ndarray):
        self._frame, self._grabbed = 0, 0
        return self._action_set[int(action)]

    def _frame_step(self, action) -> FrameStep:
        reward = self._ale.act(action)
        self._frame += 1
        over = self._ale.game_over()
        if over or self._frame > self.action_repeat - POOLED_FRAMES:
            self._grab()
        return FrameStep(float(reward), terminated=over)

    def render(self) -> np.ndarray:
        """The current observation as the agent sees it.

        Returns:
            np.ndarray: uint8 ``(image_size, image_size, 3)``: the max over the
            screens read in the last agent step (the screen after the no-ops right
            after a reset), resized bilinearly.
        """
        from PIL import Image

        if self._grabbed >= POOLED_FRAMES:
            screen = np.maximum(self._screens[0], self._screens[1], out=self._pooled)
        else:
            screen = self._screens[0]
        size = (self.image_size, self.image_size)
        return np.asarray(Image.fromarray(screen).resize(size, Image.BILINEAR))

    def _observe(self) -> torch.Tensor:
        # (H, W, 3) -> (3, H, W), contiguous copy
        return torch.from_numpy(np.ascontiguousarray(self.render().transpose(2, 0, 1)))

    def seed_env(self, seed: int | None) -> None:
        self._rng = np.random.default_rng(seed)


@dataclass(frozen=True, kw_only=True)
class AtariSettings(EnvSettings):
    """The settings of an Atari env: :class:`~torchrl_r2.envs.EnvSettings` and the no-ops at a reset.

    Args:
        noop_max (int, optional): Most no-op frames at a reset. Defaults to :data:`NOOP_MAX`.

    Examples:
        >>> AtariSettings().noop_max == NOOP_MAX
        True
    """

    noop_max: int = NOOP_MAX


def build_atari(task: str, settings: AtariSettings) -> TransformedEnv:
    """The :data:`ATARI` entry's builder: an Atari game as the R2-Dreamer authors' ``envs/atari.py``
    builds it.

    :class:`AtariEnv` (action repeat 4 with a max-pool over the last two frames,
    64x64 RGB, up to 30 no-ops, no sticky actions, the minimal action set, lives
    unused, no reward clipping, 108,000-frame episodes: the :data:`ATARI` entry's
    defaults) and an :class:`~torchrl.envs.InitTracker`. Its action spec is
    ``Categorical``; :func:`~torchrl_r2.envs.make_env`, which builds it, gives it
    one-hot actions.

    Args:
        task (str): ``"atari_<game>"``, one of :data:`ATARI100K_TASKS` or another
            ROM that ships with ale-py.
        settings (AtariSettings): Resolved (:meth:`~torchrl_r2.envs.Suite.resolved`); its
            ``seed`` seeds the no-op draws.

    Keys written: those of :class:`AtariEnv` plus ``"is_init"`` bool ``(1,)``.

    Raises:
        ValueError: ``task`` is not an Atari task, or ``from_pixels=False``.
        ImportError: ale-py is not installed (the ``atari`` extra).

    Examples:
        >>> env = build_atari("atari_breakout", ATARI.resolved(AtariSettings(time_limit=40)))
        >>> rollout = env.rollout(100)
        >>> print(rollout.shape, rollout["next", "pixels"].dtype, env.action_spec.n)
        torch.Size([10]) torch.uint8 4
    """
    game = atari_game(task)
    if not settings.from_pixels:
        raise ValueError(f"Atari ({task!r}) has no state vector: use from_pixels=True.")
    env = AtariEnv(game, noop_max=settings.noop_max, seed=settings.seed, **settings.frame_options())
    return TransformedEnv(env, InitTracker())


#: Atari 100k's entry of :data:`~torchrl_r2.envs.SUITES`: its defaults are written here only.
ATARI = register_suite(
    Suite(
        name="atari",
        title="Atari 100k",
        build=build_atari,
        time_limit=108_000,
        action_repeat=4,
        tasks=ATARI100K_TASKS,
        accepts=is_atari_task,
        settings=AtariSettings,
    )
)
