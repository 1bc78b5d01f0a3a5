"""The registry of representation methods: one entry per ``rep_loss`` name.

A :class:`RepresentationMethod` says everything the library needs to know about
one representation objective: how to build its world-model loss, which extra
networks (:class:`Head`) :class:`~torchrl_r2.modules.DreamerNets` builds for it,
which nested dataclass of :class:`~torchrl_r2.R2DreamerConfig` holds its settings,
its optional per-update step (DreamerPro's EMA target), and two flags the
builders and the Trainer check (pixels only; augments its own inputs). The five
built-in methods are registered by :mod:`torchrl_r2.methods`; a new method is one
:func:`register_method` call (plus, if it has settings, its dataclass as a field
of ``R2DreamerConfig`` or of a subclass, so that Hydra can see it).

:data:`REP_LOSSES`, :data:`MODEL_LOSSES` and :data:`MODEL_UPDATERS` are read-only
live views of the registry, kept for the code that used them as a tuple and two
dicts. This module imports nothing else of the package, so that the config can
check names against it.
"""
from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from tensordict.nn import TensorDictSequential
    from tensordict.utils import NestedKey
    from torch import nn
    from torchrl.objectives import LossModule
    from torchrl.objectives.utils import TargetNetUpdater

    from torchrl_r2.config import R2DreamerConfig
    from torchrl_r2.modules.world_model import DreamerNets

__all__ = [
    "Head",
    "METHODS",
    "MODEL_LOSSES",
    "MODEL_UPDATERS",
    "REP_LOSSES",
    "RepresentationMethod",
    "check_registration",
    "get_method",
    "register_method",
    "unregister_method",
]


@dataclass(frozen=True)
class Head:
    """A network that a representation method adds to :class:`~torchrl_r2.modules.DreamerNets`.

    Args:
        name (str): The ``DreamerNets`` attribute it is stored under
            (``"projector"``, ``"decoder"``, ``"prototype_heads"``).
        build (callable): ``build(nets) -> nn.Module``, called while ``nets`` is
            built, after the encoder and the RSSM (``nets.state_dim``,
            ``nets.belief_dim``, ``nets.embed_dim``, ``nets.config`` are set) and
            before the reward, continue, actor and critic networks.
        out_key (NestedKey, optional): The world-model entry it writes from the
            posterior ``[("next", "state"), ("next", "belief")]``, e.g.
            ``("next", "projection")``. ``None`` (the default): the head is not part
            of the world model; the loss calls it (DreamerPro's prototypes).

    Examples:
        >>> from torchrl_r2.registry import Head
        >>> from torchrl_r2.modules import Projector
        >>> head = Head("projector", lambda nets: Projector(nets.state_dim, nets.belief_dim, nets.embed_dim),
        ...             out_key=("next", "projection"))
        >>> head.name, head.out_key
        ('projector', ('next', 'projection'))
    """

    name: str
    build: Callable[[DreamerNets], nn.Module]
    out_key: NestedKey | None = None


@dataclass(frozen=True)
class RepresentationMethod:
    """One representation objective, selected by ``R2DreamerConfig.rep_loss``.

    Args:
        name (str): The ``rep_loss`` name (``"r2dreamer"``).
        title (str): How messages name it (``"R2-Dreamer"``).
        build_loss (callable): ``build_loss(config, world_model, nets) ->
            LossModule`` with TorchRL's ``DreamerV3ModelLoss`` interface
            (``forward(sample) -> (losses, posterior)``, ``tensor_keys.pixels``);
            :func:`torchrl_r2.make_model_loss` then points its ``pixels`` key at
            the observation.
        heads (tuple of Head, optional): The networks it needs besides the
            encoder, the RSSM and the reward and continue heads. Defaults to ``()``.
        settings (str, optional): The field of ``R2DreamerConfig`` holding its own
            nested dataclass (``"dreamer_pro"`` for :class:`~torchrl_r2.config.DreamerProConfig`,
            Hydra ``model.dreamer_pro.*``); the builders read it. ``None`` (the
            default): no settings of its own.
        build_updater (callable, optional): ``build_updater(config, loss) ->
            TargetNetUpdater``, stepped after every optimiser step next to the slow
            critic's update (DreamerPro's EMA target). Defaults to ``None``.
        pixels_only (bool, optional): Needs ``(C, H, W)`` image observations.
            Defaults to ``False``.
        augments_itself (bool, optional): Augments its own inputs, so the
            Trainer refuses ``train.random_shift`` with it. Defaults to ``False``.

    Examples:
        >>> from torchrl_r2.registry import get_method
        >>> method = get_method("dreamerpro")
        >>> method.title, [head.name for head in method.heads], method.settings
        ('DreamerPro', ['prototype_heads'], 'dreamer_pro')
        >>> method.pixels_only, method.augments_itself, method.build_updater is not None
        (True, True, True)
    """

    name: str
    title: str
    build_loss: Callable[[R2DreamerConfig, TensorDictSequential, DreamerNets], LossModule]
    heads: tuple[Head, ...] = ()
    settings: str | None = None
    build_updater: Callable[[R2DreamerConfig, LossModule], TargetNetUpdater] | None = None
    pixels_only: bool = False
    augments_itself: bool = False


_METHODS: dict[str, RepresentationMethod] = {}


def register_method(method: RepresentationMethod, *, replace: bool = False) -> RepresentationMethod:
    """Add ``method`` to the registry under ``method.name`` and return it.

    Args:
        method (RepresentationMethod): The entry.
        replace (bool, optional): Allow replacing an entry of the same name.
            Defaults to ``False`` (a taken name raises ``ValueError``).

    Examples:
        >>> from torchrl_r2.registry import RepresentationMethod, get_method, register_method
        >>> from torchrl_r2.registry import unregister_method
        >>> plain = get_method("none")
        >>> method = register_method(RepresentationMethod("plain", "Plain", plain.build_loss))
        >>> "plain" in REP_LOSSES
        True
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
    _METHODS[method.name] = method
    return method


def check_registration(
    entry: Any,
    kind: type,
    registered: Mapping[str, Any],
    *,
    replace: bool,
    noun: str,
    label: str,
    callables: Sequence[str],
) -> None:
    """The checks every registry of the package runs before it adds ``entry`` under ``entry.name``.

    Args:
        entry: The new entry (a dataclass with a ``name``).
        kind (type): The class entries must be.
        registered (Mapping): The registry so far.
        replace (bool): Whether a taken name may be replaced.
        noun (str): What an entry is called in messages (``"method"``, ``"suite"``).
        label (str): How messages name the entry, a format string of its name (``"rep_loss={!r}"``).
        callables (sequence of str): The entry's fields that must be callable or ``None``.

    Raises:
        TypeError: ``entry`` is not a ``kind``, or a field of ``callables`` is not callable.
        ValueError: an empty name, or a taken one without ``replace``.

    Examples:
        >>> check_registration(get_method("none"), RepresentationMethod, METHODS, replace=False, noun="method",
        ...                    label="rep_loss={!r}", callables=("build_loss",))
        Traceback (most recent call last):
        ...
        ValueError: rep_loss='none' is already registered; pass replace=True to replace it.
    """
    if not isinstance(entry, kind):
        raise TypeError(f"register_{noun} takes a {kind.__name__}, got {type(entry).__name__}.")
    if not isinstance(entry.name, str) or not entry.name:
        raise ValueError(f"a {noun} needs a non-empty str name, got {entry.name!r}.")
    name = label.format(entry.name)
    if entry.name in registered and not replace:
        raise ValueError(f"{name} is already registered; pass replace=True to replace it.")
    for field in callables:
        value = getattr(entry, field)
        if value is not None and not callable(value):
            raise TypeError(f"{name}: {field} must be callable, got {type(value).__name__}.")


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
        raise ValueError(f"rep_loss={name!r} is unknown; choose one of {tuple(_METHODS)}.")
    return method


class _Names(Sequence):
    """The registered names, in registration order; compares and prints as a tuple."""

    def __getitem__(self, index):
        return tuple(_METHODS)[index]

    def __len__(self) -> int:
        return len(_METHODS)

    def __contains__(self, name: object) -> bool:
        return name in _METHODS

    def __repr__(self) -> str:
        return repr(tuple(_METHODS))


class _View(Mapping):
    """``name -> attribute`` of every registered method whose attribute is set."""

    def __init__(self, attribute: str | None):
        self._attribute = attribute

    def _value(self, method: RepresentationMethod) -> Any:
        return method if self._attribute is None else getattr(method, self._attribute)

    def __getitem__(self, name: str) -> Any:
        value = self._value(_METHODS[name])
        if value is None:
            raise KeyError(name)
        return value

    def __iter__(self) -> Iterator[str]:
        return (name for name, method in _METHODS.items() if self._value(method) is not None)

    def __len__(self) -> int:
        return sum(1 for _ in self)

    def __repr__(self) -> str:
        return repr(dict(self))


#: Every registered method by name (read-only).
METHODS: Mapping[str, RepresentationMethod] = _View(None)
#: The ``rep_loss`` names, in registration order (a read-only sequence that prints as a tuple).
REP_LOSSES: Sequence[str] = _Names()
#: ``rep_loss`` name -> ``build_loss(config, world_model, nets)``.
MODEL_LOSSES: Mapping[str, Callable] = _View("build_loss")
#: ``rep_loss`` name -> ``build_updater(config, loss)``, for the methods that have one.
MODEL_UPDATERS: Mapping[str, Callable] = _View("build_updater")
