"""DMC-Subtle: five DMC tasks whose task-critical objects are scaled down.

The paper's stress test for representation learning (Sec. 4.4, Appendix
``app:dmc_subtle_details``): the object the agent must see is shrunk to a few pixels
of the 64x64 frame. We build each task as the authors' ``envs/dmc_subtle.py`` does: a
suite domain's XML is parsed with lxml, one size attribute is divided, and the
``Physics`` is compiled from the edited string (nothing is written to disk), or the
suite task is constructed with a smaller target.

Task, base suite task, change:

- ``ball_in_cup_catch_subtle`` (ball_in_cup catch): geom ``ball`` size and tendon
  ``string`` width x1/12 (0.025 -> 0.00208, 0.003 -> 0.00025).
- ``cartpole_swingup_subtle`` (cartpole swingup): the capsule radius of the ``pole``
  default class x1/20 (0.045 -> 0.00225).
- ``finger_turn_subtle`` (finger turn_hard): ``Turn(target_radius=0.03 / 2)``, the
  site ``target`` becomes 0.015.
- ``point_mass_subtle`` (point_mass easy): geoms ``target`` (0.015 -> 0.0025) and
  ``pointmass`` (0.01 -> 0.00167) x1/6.
- ``reacher_subtle`` (reacher hard): ``Reacher(target_size=0.015 / 3)``, the geom
  ``target`` becomes 0.005.

Everything else is the suite's: integrator, control timestep (0.02 s for ball_in_cup
and finger), rewards, observations and time limit (1000 control steps); the target
sizes, time limits and control timesteps are read from the suite modules' constants
(``reacher._SMALL_TARGET``, ``finger._HARD_TARGET_SIZE``, ...), as the reference
does (they exist in dm_control 1.0.28 and 1.0.49 alike). Side effects
of the reference's construction, kept on purpose so that results compare with the
paper's curves:

- ball_in_cup: the ball has no explicit mass, so its density-based mass falls
  12^3 = 1728 times (0.0654 -> 3.79e-5 kg); the "ball in cup" check uses
  ``target size - ball size`` and becomes slightly easier.
- cartpole: the pole's mass is explicit (0.1 kg) and stays, but MuJoCo derives its
  inertia from the capsule's shape: about its centre of mass it falls 11%
  (0.00942 -> 0.00838 kg m^2), so the swing dynamics change slightly.
- point_mass: the mass is explicit (0.3 kg) and the body only slides, so the
  dynamics do not change.
- finger and reacher: the reward region shrinks with the target (reacher: reward
  radius target + finger = 0.015 instead of 0.025).
- point_mass (**deviation from the paper's text**): the paper says the goal "is
  removed as it is always at the center". The reference instead shrinks the goal geom
  6x, and the suite's reward uses that geom's size as both the tolerance bound and
  the margin, so the reward becomes 6 times more peaked around the centre. We follow
  the reference, which produced the published curves.

At 64x64 the reacher target and finger target stay visible (a few pixels); the ball,
the pole and the point mass are mostly sub-pixel and often absent from the frame
(making one of them transparent changes no pixel of the frame in most states, where
the unmodified tasks' objects cover 4 to 75 pixels). All five render camera 0.

Use them through :func:`torchrl_r2.envs.make_env` (pixels or proprio, action repeat
below one render, time limit in frames), which builds them with their own suite entry, :data:`DMC_SUBTLE` (builder
:func:`build_dmc_subtle`); :func:`load_subtle_env` returns the raw
``dm_control.rl.control.Environment``. dm_control and lxml are imported lazily:
import torchrl/tensordict first (docs/training.md, "Headless rendering and import
order").
"""

from __future__ import annotations

from collections.abc import Callable

from torchrl.envs import TransformedEnv

from torchrl_r2.envs.dmc import DMC, DMCSettings, dmc_env
from torchrl_r2.envs.requirements import require_dm_control
from torchrl_r2.envs.suites import OBSERVATION_KEYS, Suite, register_suite

__all__ = ["DMC_SUBTLE", "DMC_SUBTLE_TASKS", "build_dmc_subtle", "load_subtle_env"]

DMC_SUBTLE_TASKS: tuple[str, ...] = (
    "ball_in_cup_catch_subtle",
    "cartpole_swingup_subtle",
    "finger_turn_subtle",
    "point_mass_subtle",
    "reacher_subtle",
)
"""The five DMC-Subtle tasks of the paper (Appendix ``app:dmc_subtle_details``)."""


def _suite_constant(module, name: str) -> float:
    """A module-level constant of a dm_control suite domain, e.g. ``reacher._SMALL_TARGET``.

    dm_control keeps its tasks' sizes, time limits and control timesteps private to
    each domain module and has no public accessor; the subtle tasks need exactly the
    suite's values (as the reference reads them), so they are read here, in one place.
    """
    return getattr(module, name)


def _shrunk_physics(domain, edits: tuple[tuple[str, str], ...], divisor: int):
    """Compiles ``domain``'s model with each ``(xpath, attribute)`` divided by ``divisor``.

    Every number of the attribute is divided (a sphere or a fromto capsule has a single
    size, a tendon a single width). Each XPath must match exactly one element.
    """
    from lxml import etree

    xml, assets = domain.get_model_and_assets()
    root = etree.fromstring(xml, etree.XMLParser(remove_blank_text=True))
    for xpath, attribute in edits:
        elements = root.findall(xpath)
        if len(elements) != 1 or elements[0].get(attribute) is None:
            raise RuntimeError(
                f"DMC-Subtle expects exactly one element {xpath!r} with a {attribute!r} "
                f"attribute in dm_control's {domain.__name__} model; found {len(elements)}. "
                "The suite's XML changed: use dm_control 1.0.28 (the 'dmc' extra)."
            )
        values = elements[0].get(attribute).split()
        elements[0].set(attribute, " ".join(repr(float(v) / divisor) for v in values))
    return domain.Physics.from_xml_string(etree.tostring(root), assets)


def _environment(domain, physics, task, time_limit: float | None, **kwargs):
    """``control.Environment`` with the domain's default time limit when ``None``."""
    from dm_control.rl import control

    if time_limit is None:
        time_limit = _suite_constant(domain, "_DEFAULT_TIME_LIMIT")
    return control.Environment(physics, task, time_limit=time_limit, **kwargs)


def _ball_in_cup_catch(random, time_limit: float | None):
    from dm_control.suite import ball_in_cup

    edits = ((".//geom[@name='ball']", "size"), (".//tendon/spatial[@name='string']", "width"))
    physics = _shrunk_physics(ball_in_cup, edits, divisor=12)
    step = _suite_constant(ball_in_cup, "_CONTROL_TIMESTEP")
    return _environment(ball_in_cup, physics, ball_in_cup.BallInCup(random=random), time_limit, control_timestep=step)


def _cartpole_swingup(random, time_limit: float | None):
    from dm_control.suite import cartpole

    # the pole geom inherits its radius from the "pole" default class
    physics = _shrunk_physics(cartpole, ((".//default/default[@class='pole']/geom", "size"),), divisor=20)
    return _environment(cartpole, physics, cartpole.Balance(swing_up=True, sparse=False, random=random), time_limit)


def _finger_turn(random, time_limit: float | None):
    from dm_control.suite import finger

    physics = finger.Physics.from_xml_string(*finger.get_model_and_assets())
    # the task writes the target site's size at every episode start
    task = finger.Turn(target_radius=_suite_constant(finger, "_HARD_TARGET_SIZE") / 2, random=random)
    return _environment(
        finger, physics, task, time_limit, control_timestep=_suite_constant(finger, "_CONTROL_TIMESTEP")
    )


def _point_mass(random, time_limit: float | None):
    from dm_control.suite import point_mass

    edits = ((".//geom[@name='target']", "size"), (".//geom[@name='pointmass']", "size"))
    physics = _shrunk_physics(point_mass, edits, divisor=6)
    return _environment(point_mass, physics, point_mass.PointMass(randomize_gains=False, random=random), time_limit)


def _reacher(random, time_limit: float | None):
    from dm_control.suite import reacher

    physics = reacher.Physics.from_xml_string(*reacher.get_model_and_assets())
    # the task writes the target geom's size at every episode start
    task = reacher.Reacher(target_size=_suite_constant(reacher, "_SMALL_TARGET") / 3, random=random)
    return _environment(reacher, physics, task, time_limit)


_BUILDERS: dict[str, Callable] = {
    "ball_in_cup_catch_subtle": _ball_in_cup_catch,
    "cartpole_swingup_subtle": _cartpole_swingup,
    "finger_turn_subtle": _finger_turn,
    "point_mass_subtle": _point_mass,
    "reacher_subtle": _reacher,
}


def load_subtle_env(task: str, *, random=None, time_limit: float | None = None):
    """Builds one DMC-Subtle task as a raw dm_control environment.

    Args:
        task (str): one of :data:`DMC_SUBTLE_TASKS`, e.g. ``"reacher_subtle"``.
        random (int or numpy.random.RandomState, optional): the task's random seed or
            state, as the suite's ``task_kwargs={"random": ...}``. Defaults to ``None``.
        time_limit (float, optional): episode length in seconds; ``None`` keeps the
            base task's (1000 control steps). :func:`build_dmc_subtle` passes ``inf``
            and truncates in frames itself. Defaults to ``None``.

    Returns:
        dm_control.rl.control.Environment: the environment (its ``physics`` holds
        the shrunk model; the finger and reacher targets are resized at each reset).

    Raises:
        ValueError: ``task`` is not a DMC-Subtle task; the message lists them.
        ImportError: dm_control is not installed (the ``dmc`` extra).

    Examples:
        >>> env = load_subtle_env("point_mass_subtle", random=0)
        >>> timestep = env.reset()
        >>> print(env.physics.named.model.geom_size["target", 0], env.action_spec().shape)
        0.0025 (2,)
    """
    if task not in _BUILDERS:
        raise ValueError(f"task must be a DMC-Subtle task; got {task!r}. Valid names: {', '.join(DMC_SUBTLE_TASKS)}.")
    require_dm_control()
    return _BUILDERS[task](random, time_limit)


def build_dmc_subtle(task: str, settings: DMCSettings) -> TransformedEnv:
    """The :data:`DMC_SUBTLE` entry's builder: :func:`load_subtle_env` as the package's DMC env.

    The task loaded with ``random=settings.seed`` and no time limit of its own, then
    :func:`~torchrl_r2.envs.dmc.dmc_env` (action repeat below one render, truncation
    after ``settings.time_limit`` frames, an ``InitTracker``).

    Args:
        task (str): One of :data:`DMC_SUBTLE_TASKS`.
        settings (DMCSettings): Resolved (:meth:`~torchrl_r2.envs.Suite.resolved`); its
            ``camera_id`` ``None`` is camera 0 (none of the five domains is quadruped or fish).

    Examples:
        >>> from torchrl_r2.envs import EnvSettings
        >>> env = build_dmc_subtle("reacher_subtle", DMC_SUBTLE.resolved(EnvSettings(from_pixels=False)))
        >>> env.reset()["observation"].shape
        torch.Size([6])
    """
    dm_env = load_subtle_env(task, random=settings.seed, time_limit=float("inf"))
    return dmc_env(dm_env, settings, camera_id=0 if settings.camera_id is None else settings.camera_id)


#: DMC-Subtle's entry of :data:`~torchrl_r2.envs.SUITES`: DMC tasks with shrunk objects, so DMC's episode
#: length and action repeat.
DMC_SUBTLE = register_suite(
    Suite(
        name="dmc_subtle",
        title="DMC-Subtle",
        build=build_dmc_subtle,
        time_limit=DMC.time_limit,
        action_repeat=DMC.action_repeat,
        tasks=DMC_SUBTLE_TASKS,
        observation_keys=OBSERVATION_KEYS,
        shadow_map=True,
        settings=DMCSettings,
    )
)
