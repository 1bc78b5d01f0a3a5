"""The registry of representation methods: one :class:`RepresentationMethod` entry per ``rep_loss`` name.

An entry says everything the library needs to know about one representation
objective: its settings dataclass (a nested field of
:class:`~torchrl_r2.R2DreamerConfig`, Hydra ``model.<settings_name>.*``), the
extra networks (:class:`Head`) :class:`~torchrl_r2.modules.DreamerNets` builds for
it, how to build its world-model loss, its optional per-update step (DreamerPro's
EMA target), and two flags the builders and the Trainer check (pixels only;
augments its own inputs). Each method of :mod:`torchrl_r2.methods` registers its
own entry when it is imported; a new method is one module that does the same
(``docs/extending.md``).

This module imports nothing of the package but the settings' base class, so that
the config can read the registered settings without importing a loss.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, is_dataclass
from typing import TYPE_CHECKING, Any

from torchrl_r2.loss_settings import MethodSettings, WorldModelWeights
from torchrl_r2.validation import check_registration

if TYPE_CHECKING:
    from tensordict.nn import TensorDictSequential
    from tensordict.utils import NestedKey
    from torch import nn
    from torchrl.objectives import LossModule
    from torchrl.objectives.utils import TargetNetUpdater

__all__ = [
    "Head",
    "RepresentationMethod",
    "get_method",
    "method_names",
    "method_settings",
    "register_method",
    "unregister_method",
]


@dataclass(frozen=True)
class Head:
    """A network that a representation method adds to :class:`~torchrl_r2.modules.DreamerNets`.

    Args:
        name (str): The ``DreamerNets`` attribute it is stored under
            (``"projector"``, ``"decoder"``, ``"prototype_heads"``).
        build (callable): ``build(nets, settings) -> nn.Module``, called while ``nets``
            is built, after the encoder and the RSSM (``nets.state_dim``,
            ``nets.belief_dim``, ``nets.embed_dim``, ``nets.config`` are set) and
            before the reward, continue, actor and critic networks; ``settings`` is
            the method's (``None`` for a method without settings).
        out_key (NestedKey, optional): The world-model entry it writes from the
            posterior ``[("next", "state"), ("next", "belief")]``, e.g.
            ``("next", "projection")``. ``None`` (the default): the head is not part
            of the world model; the loss calls it (DreamerPro's prototypes).

    Examples:
        >>> from torchrl_r2.methods import Head
        >>> from torchrl_r2.modules import Projector
        >>> head = Head("projector", lambda nets, settings: Projector(nets.state_dim, nets.belief_dim, nets.embed_dim),
        ...             out_key=("next", "projection"))
        >>> head.name, head.out_key
        ('projector', ('next', 'projection'))
    """

    name: str
    build: Callable[[Any, MethodSettings | None], nn.Module]
    out_key: NestedKey | None = None


@dataclass(frozen=True)
class RepresentationMethod:
    """One representation objective, selected by ``R2DreamerConfig.rep_loss`` (Hydra ``model.method``).

    Args:
        name (str): The ``rep_loss`` name (``"r2dreamer"``).
        title (str): How messages name it (``"R2-Dreamer"``).
        build_loss (callable): ``build_loss(world_model, nets, settings, weights) ->
            LossModule`` with TorchRL's ``DreamerV3ModelLoss`` interface
            (``forward(sample) -> (losses, posterior)``, ``tensor_keys.pixels``):
            ``world_model`` is ``nets.world_model()``, ``settings`` the method's own
            (an instance of ``settings``, or ``None``) and ``weights`` the shared
            :class:`~torchrl_r2.loss_settings.WorldModelWeights`;
            :func:`torchrl_r2.make_model_loss` then points its ``pixels`` key at the observation.
        heads (tuple of Head, optional): The networks it needs besides the
            encoder, the RSSM and the reward and continue heads. Defaults to ``()``.
        settings (type, optional): Its settings, a dataclass subclassing
            :class:`~torchrl_r2.loss_settings.MethodSettings` whose fields all have
            defaults. ``R2DreamerConfig`` gains a field of this type named
            ``settings_name``. Defaults to ``None``: no settings of its own.
        settings_name (str, optional): That field's name, a Python identifier (Hydra
            ``model.<settings_name>.<field>``). Defaults to ``name`` when the method
            has settings.
        build_updater (callable, optional): ``build_updater(loss, settings) ->
            TargetNetUpdater``, stepped after every optimiser step next to the slow
            critic's update (DreamerPro's EMA target). Defaults to ``None``.
        pixels_only (bool, optional): Needs ``(C, H, W)`` image observations.
            Defaults to ``False``.
        augments_itself (bool, optional): Augments its own inputs, so the
            Trainer refuses ``train.random_shift`` with it. Defaults to ``False``.

    Examples:
        >>> from torchrl_r2.methods import get_method
        >>> method = get_method("dreamerpro")
        >>> method.title, [head.name for head in method.heads], method.settings_name
        ('DreamerPro', ['prototype_heads'], 'dreamer_pro')
        >>> method.settings.__name__, method.pixels_only, method.augments_itself
        ('DreamerProConfig', True, True)
    """

    name: str
    title: str
    build_loss: Callable[[TensorDictSequential, Any, MethodSettings | None, WorldModelWeights], LossModule]
    heads: tuple[Head, ...] = ()
    settings: type[MethodSettings] | None = None
    settings_name: str | None = None
    build_updater: Callable[[LossModule, MethodSettings | None], TargetNetUpdater] | None = None
    pixels_only: bool = False
    augments_itself: bool = False

    def __post_init__(self) -> None:
        if self.settings is not None and self.settings_name is None:
            object.__setattr__(self, "settings_name", self.name)


_METHODS: dict[str, RepresentationMethod] = {}


def register_method(method: RepresentationMethod, *, replace: bool = False) -> RepresentationMethod:
    """Add ``method`` to the registry under ``method.name`` and return it.

    Args:
        method (RepresentationMethod): The entry.
        replace (bool, optional): Allow replacing an entry of the same name.
            Defaults to ``False`` (a taken name raises ``ValueError``).

    Raises:
        TypeError: not an entry, a builder that is not callable, or settings that are
            not a :class:`~torchrl_r2.loss_settings.MethodSettings` dataclass.
        ValueError: a taken name, heads that clash, or a settings name that is not an
            identifier or that another method uses for other settings.

    Examples:
        >>> from torchrl_r2.methods import RepresentationMethod, get_method, method_names
        >>> plain = get_method("none")
        >>> method = register_method(RepresentationMethod("plain", "Plain", plain.build_loss))
        >>> method_names()[-1]
        'plain'
        >>> unregister_method("plain") is method
        True
    """
    check_registration(
        method, RepresentationMethod, _METHODS, replace=replace, noun="method", label="rep_loss={!r}",
        callables=("build_loss", "build_updater"),
    )
    names = [head.name for head in method.heads if isinstance(head, Head)]
    if len(names) != len(method.heads) or len(set(names)) != len(names):
        raise ValueError(
            f"{method.name}: heads must be Head entries with distinct names; got {method.heads!r}."
        )
    if method.settings is not None:
        _check_settings(method)
    _METHODS[method.name] = method
    return method


def _check_settings(method: RepresentationMethod) -> None:
    settings, name = method.settings, method.settings_name
    if not (isinstance(settings, type) and issubclass(settings, MethodSettings) and is_dataclass(settings)):
        raise TypeError(
            f"rep_loss={method.name!r}: settings must be a dataclass subclassing MethodSettings, got {settings!r}."
        )
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"rep_loss={method.name!r}: settings_name must be a Python identifier, got {name!r}.")
    for other in _METHODS.values():
        if other.name != method.name and other.settings_name == name and other.settings is not settings:
            raise ValueError(
                f"rep_loss={method.name!r}: settings_name {name!r} holds the {other.settings.__name__} of "
                f"rep_loss={other.name!r}; choose another name."
            )


def unregister_method(name: str) -> RepresentationMethod:
    """Remove the method registered as ``name`` and return it (see :func:`register_method`)."""
    get_method(name)
    return _METHODS.pop(name)


def get_method(name: str) -> RepresentationMethod:
    """The method registered as ``name``; an unknown name raises ``ValueError`` listing the known ones.

    Examples:
        >>> get_method("r2dreamer").title
        'R2-Dreamer'
        >>> get_method("barlow")
        Traceback (most recent call last):
        ...
        ValueError: rep_loss='barlow' is unknown; choose one of ('r2dreamer', 'dreamer', 'infonce', 'dreamerpro', 'none').
    """
    method = _METHODS.get(name) if isinstance(name, str) else None
    if method is None:
        raise ValueError(f"rep_loss={name!r} is unknown; choose one of {method_names()}.")
    return method


def method_names() -> tuple[str, ...]:
    """The registered ``rep_loss`` names, in registration order.

    Examples:
        >>> method_names()
        ('r2dreamer', 'dreamer', 'infonce', 'dreamerpro', 'none')
    """
    return tuple(_METHODS)


def method_settings() -> dict[str, type[MethodSettings]]:
    """``settings_name -> settings class`` of the registered methods that have settings, in registration order.

    The nested fields of :class:`~torchrl_r2.R2DreamerConfig`, one per entry.

    Examples:
        >>> {name: settings.__name__ for name, settings in method_settings().items()}
        {'barlow_twins': 'BarlowTwinsConfig', 'reconstruction': 'ReconstructionConfig', 'infonce': 'InfoNCEConfig', 'dreamer_pro': 'DreamerProConfig'}
    """
    return {m.settings_name: m.settings for m in _METHODS.values() if m.settings is not None}
