"""The suite table: one :class:`Suite` entry per task family, the only place a task name is looked up.

:func:`~torchrl_r2.envs.make_env` builds a task through the entry that claims its
name (:meth:`Suite.make`, from an :class:`EnvSettings`), and
:class:`~torchrl_r2.training.RunConfig` takes its default episode length and
action repeat from the same entry, the only place a suite's defaults are written;
the Trainer's evaluation logs the entry's extras (Meta-World's ``success``). A new
suite is one module with its env (an :class:`~torchrl_r2.envs.base.ActionRepeatEnv`
subclass), a builder ``build(task, settings)``, its task list and one
:func:`register_suite` call, which the module makes when it is imported (each
built-in suite's module does; :mod:`torchrl_r2.envs` imports them, in the order of
:data:`SUITES`). Entries are matched in registration order; a name two entries claim
is an error, so the suites never overlap silently.
"""

from __future__ import annotations

import dataclasses
import difflib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import torch
from torchrl.envs import EnvBase

from torchrl_r2.envs.actions import one_hot_actions
from torchrl_r2.registry import Registry
from torchrl_r2.validation import check_number

__all__ = [
    "OBSERVATION_KEYS",
    "SUITES",
    "EnvSettings",
    "Suite",
    "ensure_registered",
    "register_suite",
    "suite_of",
]

#: The observation modes an entry may offer: rendered frames, or the simulator's state vector.
OBSERVATION_KEYS = ("pixels", "observation")


@dataclass(frozen=True, kw_only=True)
class EnvSettings:
    """How to build one task's env: what every suite's builder takes.

    A suite with settings of its own subclasses it and names the subclass in its entry
    (:attr:`Suite.settings`): DMC's and DMC-Subtle's ``camera_id``
    (:class:`~torchrl_r2.envs.dmc.DMCSettings`), Atari's ``noop_max``
    (:class:`~torchrl_r2.envs.atari.AtariSettings`). :func:`~torchrl_r2.envs.make_env`
    builds the suite's class from its keywords.

    Args:
        from_pixels (bool, optional): Rendered frames (``"pixels"``) or the
            simulator's state vector (``"observation"``). Defaults to ``True``.
        image_size (int, optional): Square frame size. Defaults to ``64``.
        action_repeat (int, optional): Simulator frames per agent step. Defaults to
            ``None``: the suite's (:attr:`Suite.action_repeat`).
        time_limit (int, optional): Episode length in frames. Defaults to ``None``:
            the suite's (:attr:`Suite.time_limit`).
        seed (int, optional): Task seed. Defaults to ``0``.
        device (torch.device or str, optional): Output device. Defaults to ``"cpu"``.
        shadow_size (int, optional): Side in texels of the MuJoCo scene's shadow map,
            for the suites whose entry has ``shadow_map=True`` (DMC, DMC-Subtle,
            Meta-World). Defaults to ``None``: the task model's own (DMC 2048,
            Meta-World 4096), so frames are exactly the suite's. A smaller map renders
            faster on a software renderer and moves shadow edges only (measured in
            ``benchmarks/RESULTS.md``).

    Raises:
        TypeError, ValueError: ``shadow_size`` not a positive ``int``.

    Examples:
        >>> from torchrl_r2.envs import SUITES, EnvSettings
        >>> settings = SUITES["metaworld"].resolved(EnvSettings(image_size=32))
        >>> settings.image_size, settings.action_repeat == SUITES["metaworld"].action_repeat
        (32, True)
    """

    from_pixels: bool = True
    image_size: int = 64
    action_repeat: int | None = None
    time_limit: int | None = None
    seed: int = 0
    device: torch.device | str = "cpu"
    shadow_size: int | None = None

    def __post_init__(self) -> None:
        if self.shadow_size is not None:
            check_number("shadow_size", self.shadow_size, integer=True, low=1)

    def frame_options(self) -> dict:
        """The keywords every :class:`~torchrl_r2.envs.ActionRepeatEnv` takes (of resolved settings).

        ``image_size``, ``action_repeat``, ``time_limit`` and ``device``.

        Examples:
            >>> EnvSettings(image_size=32, action_repeat=2, time_limit=100).frame_options()["image_size"]
            32
        """
        names = ("image_size", "action_repeat", "time_limit", "device")
        return {name: getattr(self, name) for name in names}


@dataclass(frozen=True, kw_only=True)
class Suite:
    """One task family: how to build its tasks, which names are its own, and its defaults.

    Args:
        name (str): The entry's key in :data:`SUITES` (``"metaworld"``).
        title (str): How messages name it (``"Meta-World MT1"``).
        build (callable): ``build(task, settings) -> EnvBase``, ``settings`` an
            :class:`EnvSettings` with every field set (:meth:`resolved`): an env of batch
            size ``()`` with an ``InitTracker``, the keys of
            :class:`~torchrl_r2.envs.base.ActionRepeatEnv` and an action spec that is
            ``Bounded`` (float, in ``[-1, 1]``), ``OneHot``, ``MultiOneHot``,
            ``Categorical`` or ``MultiCategorical`` (:meth:`make` turns index actions
            into one-hot ones). ``from_pixels=False`` is only asked of entries whose
            ``observation_keys`` hold ``"observation"``.
        time_limit (int): Default episode length in frames (``EnvSettings.time_limit=None``,
            ``env.time_limit=None``).
        action_repeat (int): Default simulator frames per agent step.
        tasks (tuple of str, optional): The suite's listed tasks (the paper's). Defaults to ``()``.
        accepts (callable, optional): ``accepts(task) -> bool`` for names beyond ``tasks``
            (aliases such as ``"assembly"``, any dm_control suite pair). Defaults to ``None``.
        observation_keys (tuple of str, optional): The observations it offers, from
            :data:`OBSERVATION_KEYS`. Defaults to ``("pixels",)``.
        extras (Mapping[str, str], optional): Per-step bool flags its env writes,
            each mapped to the name of its per-episode list in the evaluation
            records (``{"success": "successes"}``): an episode counts when the flag is
            set at any of its steps, and the fraction of such episodes is logged as
            ``<flag>_rate``. Defaults to none.
        shadow_map (bool, optional): Its builder honours ``EnvSettings.shadow_size`` (a
            MuJoCo scene with a shadow map). :meth:`make` refuses a ``shadow_size``
            for an entry without one. Defaults to ``False``.
        metrics (Mapping[str, callable], optional): Suite scores computed from an
            evaluation's record (its extras' rates), ``name -> metric(record) -> float``
            (Crafter's ``{"crafter_score": evaluation_crafter_score}``); each goes into
            the record and is logged as ``eval/<name>``. Defaults to none.
        settings (type, optional): Its builder's settings, :class:`EnvSettings` or a
            subclass with the suite's own fields. Defaults to :class:`EnvSettings`.

    Examples:
        >>> from torchrl_r2.envs import SUITES
        >>> suite = SUITES["metaworld"]
        >>> suite.title, suite.time_limit, suite.action_repeat, dict(suite.extras)
        ('Meta-World MT1', 500, 2, {'success': 'successes'})
        >>> suite.claims("assembly"), suite.claims("walker_walk")
        (True, False)
    """

    name: str
    title: str
    build: Callable[[str, EnvSettings], EnvBase]
    time_limit: int
    action_repeat: int
    tasks: tuple[str, ...] = ()
    accepts: Callable[[str], bool] | None = None
    observation_keys: tuple[str, ...] = ("pixels",)
    extras: Mapping[str, str] = field(default_factory=lambda: MappingProxyType({}))
    shadow_map: bool = False
    metrics: Mapping[str, Callable[[Mapping], float]] = field(default_factory=lambda: MappingProxyType({}))
    settings: type[EnvSettings] = EnvSettings

    def __reduce__(self):
        # A read-only mapping does not pickle; a worker process gets plain dicts wrapped again.
        fields = {item.name: getattr(self, item.name) for item in dataclasses.fields(self)}
        fields.update(extras=dict(self.extras), metrics=dict(self.metrics))
        return _suite_from_fields, (fields,)

    def episode(self, action_repeat: int | None = None, time_limit: int | None = None) -> dict[str, int]:
        """``{"action_repeat": ..., "time_limit": ...}``: the arguments, or this suite's where they are ``None``.

        The suite's env classes take their defaults from here, so that an entry is the only
        place a suite's defaults are written.

        Examples:
            >>> from torchrl_r2.envs import SUITES
            >>> SUITES["dmc"].episode(time_limit=20) == {"action_repeat": SUITES["dmc"].action_repeat, "time_limit": 20}
            True
        """
        return {
            "action_repeat": self.action_repeat if action_repeat is None else action_repeat,
            "time_limit": self.time_limit if time_limit is None else time_limit,
        }

    def settings_from(self, task: str, fields: Mapping[str, object]) -> EnvSettings:
        """This suite's settings (:attr:`settings`) from keywords; a name they lack raises, listing theirs.

        Examples:
            >>> from torchrl_r2.envs import SUITES
            >>> SUITES["atari"].settings_from("atari_pong", {"noop_max": 0}).noop_max
            0
            >>> SUITES["crafter"].settings_from("crafter_reward", {"camera_id": 1})  # doctest: +NORMALIZE_WHITESPACE
            Traceback (most recent call last):
            ...
            TypeError: Crafter ('crafter_reward') has no env setting 'camera_id'; its settings are ['from_pixels',
                'image_size', 'action_repeat', 'time_limit', 'seed', 'device', 'shadow_size'].
        """
        names = [item.name for item in dataclasses.fields(self.settings)]
        unknown = sorted(set(fields) - set(names))
        if unknown:
            raise TypeError(f"{self.title} ({task!r}) has no env setting {unknown[0]!r}; its settings are {names}.")
        return self.settings(**fields)

    def resolved(self, settings: EnvSettings | None = None) -> EnvSettings:
        """``settings`` as this suite's class, with its ``action_repeat`` and ``time_limit`` where they are ``None``.

        Plain :class:`EnvSettings` given to a suite with a subclass of its own get that
        subclass's defaults for the other fields.

        Examples:
            >>> from torchrl_r2.envs import SUITES, EnvSettings
            >>> settings = SUITES["atari"].resolved(EnvSettings(time_limit=400))
            >>> settings.time_limit, type(settings).__name__
            (400, 'AtariSettings')
        """
        settings = settings if settings is not None else self.settings()
        if not isinstance(settings, self.settings):
            shared = {item.name: getattr(settings, item.name) for item in dataclasses.fields(EnvSettings)}
            settings = self.settings(**shared)
        return dataclasses.replace(settings, **self.episode(settings.action_repeat, settings.time_limit))

    def make(self, task: str, settings: EnvSettings | None = None) -> EnvBase:
        """Build ``task``: :attr:`build` with the :meth:`resolved` settings, index actions made one-hot.

        Args:
            task (str): One of this suite's names (:meth:`claims`).
            settings (EnvSettings, optional): Defaults to ``EnvSettings()``.

        Raises:
            ValueError: ``from_pixels=False`` for a suite without a state vector, or a
                ``shadow_size`` this suite cannot apply (``shadow_map=False``;
                :class:`EnvSettings` itself refuses one that is not a positive ``int``).

        Examples:
            >>> from torchrl_r2.envs import SUITES, EnvSettings
            >>> env = SUITES["dmc"].make("cartpole_balance", EnvSettings(from_pixels=False))
            >>> env.base_env.action_repeat == SUITES["dmc"].action_repeat
            True
        """
        settings = self.resolved(settings)
        if not settings.from_pixels and "observation" not in self.observation_keys:
            raise ValueError(
                f"{self.title} ({task!r}) has no state vector: its observations are {self.observation_keys}; "
                "use from_pixels=True."
            )
        self.check_shadow_size(task, settings.shadow_size)
        return one_hot_actions(self.build(task, settings))

    def check_shadow_size(self, task: str, shadow_size: int | None, *, name: str = "shadow_size") -> None:
        """Refuse a ``shadow_size`` this entry cannot apply (``shadow_map=False``).

        Args:
            task (str): The task, named in the error.
            shadow_size (int, optional): The requested shadow-map size; ``None`` passes.
            name (str, optional): The setting's name in the error (``"env.shadow_size"``
                in the run config). Defaults to ``"shadow_size"``.

        Raises:
            ValueError: naming the suites that take a shadow map.

        Examples:
            >>> from torchrl_r2.envs import SUITES
            >>> SUITES["dmc"].check_shadow_size("cartpole_swingup", 512)  # DMC has one
        """
        if shadow_size is None or self.shadow_map:
            return
        takers = ", ".join(suite.title for suite in SUITES.values() if suite.shadow_map)
        raise ValueError(
            f"{name} applies to the suites that render a MuJoCo shadow map ({takers}); "
            f"{self.title} ({task!r}) has none: leave it unset, got {shadow_size!r}."
        )

    def claims(self, task: str) -> bool:
        """Whether ``task`` is one of this suite's names (listed, or accepted by ``accepts``)."""
        return task in self.tasks or (self.accepts is not None and self.accepts(task))

    def describe(self) -> str:
        """``a <title> task (<tasks>)``, how the unknown-task error lists the suite."""
        names = ", ".join(self.tasks)
        if self.accepts is not None:
            accepted = f"a name {self.accepts.__name__} accepts"
            names = f"{names}, or {accepted}" if names else accepted
        return f"a {self.title} task ({names})"

    def score(self, record: Mapping) -> dict[str, float]:
        """This suite's metrics of an evaluation record that holds its extras' ``<flag>_rate`` entries.

        Returns:
            dict: ``{name: float}`` for every entry of ``metrics``; empty when the
            record holds none of the rates (a run without the extras' flags).

        Examples:
            >>> from torchrl_r2.envs import SUITES
            >>> SUITES["metaworld"].score({"success_rate": 0.5})  # no metrics of its own
            {}
        """
        if not any(f"{flag}_rate" in record for flag in self.extras):
            return {}
        return {name: float(metric(record)) for name, metric in self.metrics.items()}


def _check_suite(suite: Suite, registry: Registry[Suite]) -> None:
    """The suite table's own rule (:class:`~torchrl_r2.registry.Registry` checks the rest)."""
    for name in ("time_limit", "action_repeat"):
        value = getattr(suite, name)
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"suite {suite.name!r}: {name} must be a positive int, got {value!r}.")
    unknown = set(suite.observation_keys) - set(OBSERVATION_KEYS)
    if not suite.observation_keys or unknown:
        raise ValueError(
            f"suite {suite.name!r}: observation_keys must be a non-empty subset of {OBSERVATION_KEYS}; "
            f"got {suite.observation_keys!r}."
        )
    for name, metric in suite.metrics.items():
        if not callable(metric):
            raise TypeError(f"suite {suite.name!r}: metrics[{name!r}] must be callable, got {metric!r}.")
    if not (isinstance(suite.settings, type) and issubclass(suite.settings, EnvSettings)):
        raise TypeError(f"suite {suite.name!r}: settings must be EnvSettings or a subclass, got {suite.settings!r}.")


#: Every registered suite by name, in registration order: a read-only mapping, filled by :func:`register_suite`
#: (``SUITES.get(name)`` raises listing the names, ``SUITES.unregister(name)`` removes one).
SUITES: Registry[Suite] = Registry(Suite, label="suite {!r}", callables=("build", "accepts"), check=_check_suite)


def _suite_from_fields(fields: dict) -> Suite:
    return Suite(
        **{**fields, "extras": MappingProxyType(fields["extras"]), "metrics": MappingProxyType(fields["metrics"])}
    )


def ensure_registered(suite: Suite) -> Suite:
    """The entry registered under ``suite.name``, registering ``suite`` when there is none.

    A worker process started with ``spawn`` imports the built-in suites but not
    the entries a script registered at run time: the process that starts it hands
    over the run's entry, and the worker calls this before building an env.

    Args:
        suite (Suite): The run's entry.

    Returns:
        Suite: The entry now in :data:`SUITES` under that name.

    Examples:
        >>> from torchrl_r2.envs import SUITES, Suite, ensure_registered
        >>> toy = Suite(name="toy", title="Toy", build=lambda task, settings: None,
        ...             time_limit=100, action_repeat=1, tasks=("toy_cartpole",))
        >>> ensure_registered(toy) is toy, ensure_registered(toy) is SUITES["toy"]
        (True, True)
        >>> _ = SUITES.unregister("toy")
    """
    return SUITES[suite.name] if suite.name in SUITES else register_suite(suite)


def register_suite(suite: Suite, *, replace: bool = False) -> Suite:
    """Add ``suite`` to :data:`SUITES` under ``suite.name`` and return it
    (:meth:`~torchrl_r2.registry.Registry.register`).

    Raises:
        TypeError: ``suite`` is not a :class:`Suite`, or ``build`` / ``accepts`` / a metric is not callable.
        ValueError: a taken or empty name, a non-positive default, or an unknown observation key.

    Examples:
        >>> from torchrl_r2.envs import SUITES, Suite, register_suite
        >>> toy = register_suite(Suite(name="toy", title="Toy", build=lambda task, settings: None,
        ...                            time_limit=100, action_repeat=1, tasks=("toy_cartpole",)))
        >>> "toy" in SUITES, SUITES.unregister("toy") is toy
        (True, True)
    """
    return SUITES.register(suite, replace=replace)


def suite_of(task: str) -> Suite:
    """The one suite that claims ``task`` (see :meth:`Suite.claims`).

    Args:
        task (str): A task name, e.g. ``"walker_walk"``, ``"reacher_subtle"``, ``"assembly-v3"``.

    Returns:
        Suite: its entry in :data:`SUITES`.

    Raises:
        ValueError: no suite claims ``task`` (the message lists every suite's tasks and
            the closest listed names), or more than one does.

    Examples:
        >>> suite_of("walker_walk").name, suite_of("reacher_subtle").name, suite_of("assembly").name
        ('dmc', 'dmc_subtle', 'metaworld')
        >>> suite_of("asembly-v3")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        ValueError: task 'asembly-v3' is in no suite (did you mean 'assembly-v3' ...?). It must be ...
    """
    if not isinstance(task, str) or not task:
        raise ValueError(f"task must name an environment, e.g. 'walker_walk'; got {task!r}.")
    claiming = [suite for suite in SUITES.values() if suite.claims(task)]
    if len(claiming) > 1:
        raise ValueError(
            f"task {task!r} is claimed by more than one suite: {[suite.name for suite in claiming]}; "
            "make their task lists and accepts predicates disjoint."
        )
    if not claiming:
        listed = [name for suite in SUITES.values() for name in suite.tasks]
        close = difflib.get_close_matches(task, listed, n=3)
        hint = f" (did you mean {' or '.join(map(repr, close))}?)" if close else ""
        suites = "; ".join(suite.describe() for suite in SUITES.values())
        raise ValueError(f"task {task!r} is in no suite{hint}. It must be {suites}.")
    return claiming[0]
