"""The registry of representation methods: one :class:`RepresentationMethod` entry per ``model.method`` name.

An entry says everything the library needs to know about one representation
objective: its settings dataclass (whose ``name`` default is the method's name, and
which :class:`~torchrl_r2.R2DreamerConfig` holds as ``model.method``), the extra
networks (:class:`MethodNetwork`) :class:`~torchrl_r2.DreamerNets` builds for it, how
to build its world-model loss, its optional per-update step (DreamerPro's EMA target),
and two flags the run checks (pixels only; augments its own inputs:
:func:`~torchrl_r2.training.run_config.check_compatible`). Each method of
:mod:`torchrl_r2.methods` registers its own entry when it is imported; a method from
outside the package is one module that does the same, named in
``model.method_modules`` (``docs/extending.md``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from tensordict.nn import TensorDictSequential
from tensordict.utils import NestedKey
from torch import nn
from torchrl.objectives import LossModule
from torchrl.objectives.utils import TargetNetUpdater

from torchrl_r2.registry import Registry
from torchrl_r2.settings import MethodSettings, WorldModelWeights

__all__ = [
    "METHODS",
    "MethodNetwork",
    "NetworkSizes",
    "RepresentationMethod",
    "get_method",
    "method_names",
    "register_method",
]


@dataclass(frozen=True)
class NetworkSizes:
    """The sizes of the shared networks, which a method's own networks are built to fit.

    :class:`~torchrl_r2.DreamerNets` fills it in after the encoder and the RSSM, from
    its config and the observation.

    Args:
        state_dim (int): ``S*K``, the stochastic state.
        belief_dim (int): ``D``, the deterministic state.
        embed_dim (int): ``E``, the encoder's output.
        observation_shape (tuple of int): ``(C, H, W)`` pixels or ``(O,)`` vectors.
        units (int): Width of the MLPs.
        mlp_layers (int): Hidden layers of the MLPs.
        cnn_depth (int): Base channel count of the CNNs.
        cnn_mults (tuple of int): Their channel multipliers.
        cnn_kernel (int): Their kernel size.
        blocks (int): Blocks of the block GRU (the decoder's first layer).

    Examples:
        >>> sizes = NetworkSizes(128, 256, 512, (3, 64, 64), 64, 3, 8, (2, 3, 4, 4), 5, 8)
        >>> sizes.from_pixels, sizes.feature_dim
        (True, 384)
    """

    state_dim: int
    belief_dim: int
    embed_dim: int
    observation_shape: tuple[int, ...]
    units: int
    mlp_layers: int
    cnn_depth: int
    cnn_mults: tuple[int, ...]
    cnn_kernel: int
    blocks: int

    @property
    def from_pixels(self) -> bool:
        """Whether the observations are ``(C, H, W)`` images."""
        return len(self.observation_shape) == 3

    @property
    def feature_dim(self) -> int:
        """``S*K + D``: the RSSM feature ``[z_t; h_t]``."""
        return self.state_dim + self.belief_dim


@dataclass(frozen=True)
class MethodNetwork:
    """A network that a representation method adds to :class:`~torchrl_r2.DreamerNets`.

    Args:
        name (str): The ``DreamerNets`` attribute it is stored under
            (``"projector"``, ``"decoder"``, ``"prototype_heads"``).
        build (callable): ``build(sizes, settings) -> nn.Module``, called while the
            networks are built, after the encoder and the RSSM and before the reward,
            continue, actor and critic networks; ``sizes`` is a :class:`NetworkSizes`,
            ``settings`` the method's.
        out_key (NestedKey, optional): The world-model entry it writes from the
            posterior ``[("next", "state"), ("next", "belief")]``, e.g.
            ``("next", "projection")``. ``None`` (the default): it is not part of the
            world model; the loss calls it (DreamerPro's prototypes).

    Examples:
        >>> from torchrl_r2.modules import Projector
        >>> projector = MethodNetwork("projector", lambda sizes, settings: Projector(
        ...     sizes.state_dim, sizes.belief_dim, sizes.embed_dim), out_key=("next", "projection"))
        >>> projector.name, projector.out_key
        ('projector', ('next', 'projection'))
    """

    name: str
    build: Callable[[NetworkSizes, MethodSettings], nn.Module]
    out_key: NestedKey | None = None


@dataclass(frozen=True)
class RepresentationMethod:
    """One representation objective, selected by ``R2DreamerConfig.method`` (Hydra ``model/method=<name>``).

    Args:
        settings (type): Its settings, a dataclass subclassing
            :class:`~torchrl_r2.settings.MethodSettings` whose fields all have defaults;
            the default of its ``name`` is the method's name (:attr:`name`).
        title (str): How messages name it (``"R2-Dreamer"``).
        build_loss (callable): ``build_loss(world_model, nets, settings, weights) ->
            LossModule`` with TorchRL's ``DreamerV3ModelLoss`` interface
            (``forward(sample) -> (losses, posterior)``, ``tensor_keys.pixels``):
            ``world_model`` is ``nets.world_model()``, ``nets`` the
            :class:`~torchrl_r2.DreamerNets`, ``settings`` the method's own and
            ``weights`` the shared :class:`~torchrl_r2.settings.WorldModelWeights`;
            :func:`torchrl_r2.make_model_loss` then points its ``pixels`` key at the observation.
        networks (tuple of MethodNetwork, optional): The networks it needs besides the
            encoder, the RSSM and the reward and continue heads. Defaults to ``()``.
        build_updater (callable, optional): ``build_updater(loss, settings) ->
            TargetNetUpdater``, stepped after every optimiser step next to the slow
            critic's update (DreamerPro's EMA target). Defaults to ``None``.
        pixels_only (bool, optional): Needs ``(C, H, W)`` image observations.
            Defaults to ``False``.
        augments_itself (bool, optional): Augments its own inputs, so a run refuses
            ``train.random_shift`` with it. Defaults to ``False``.

    Examples:
        >>> from torchrl_r2.methods import get_method
        >>> method = get_method("dreamerpro")
        >>> method.title, [network.name for network in method.networks], method.settings.__name__
        ('DreamerPro', ['prototype_heads'], 'DreamerProSettings')
        >>> method.pixels_only, method.augments_itself
        (True, True)
    """

    settings: type[MethodSettings]
    title: str
    build_loss: Callable[[TensorDictSequential, nn.Module, Any, WorldModelWeights], LossModule]
    networks: tuple[MethodNetwork, ...] = ()
    build_updater: Callable[[LossModule, Any], TargetNetUpdater] | None = None
    pixels_only: bool = False
    augments_itself: bool = False

    @property
    def name(self) -> str:
        """The method's name (``model.method.name``): its settings' ``name`` default."""
        return self.settings.method_name() if _is_settings_class(self.settings) else ""


def _is_settings_class(settings: object) -> bool:
    return isinstance(settings, type) and issubclass(settings, MethodSettings) and dataclasses.is_dataclass(settings)


def _check_method(method: RepresentationMethod, registry: Registry[RepresentationMethod]) -> None:
    if not _is_settings_class(method.settings):
        raise TypeError(
            "a RepresentationMethod's settings must be a dataclass subclassing MethodSettings, "
            f"got {method.settings!r}."
        )
    if not method.name:
        raise ValueError(
            f"{method.settings.__name__} gives its field name no default; the default is the method's name "
            f'(name: str = "{method.settings.__name__.lower()}").'
        )
    names = [network.name for network in method.networks if isinstance(network, MethodNetwork)]
    if len(names) != len(method.networks) or len(set(names)) != len(names):
        raise ValueError(
            f"model.method={method.name!r}: networks must be MethodNetwork entries with distinct names; "
            f"got {method.networks!r}."
        )


#: Every registered method by name, in registration order (the five built-in ones first); ``METHODS.unregister(name)``
#: removes one.
METHODS: Registry[RepresentationMethod] = Registry(
    RepresentationMethod, label="model.method={!r}", callables=("build_loss", "build_updater"), check=_check_method
)


def register_method(method: RepresentationMethod, *, replace: bool = False) -> RepresentationMethod:
    """Add ``method`` to :data:`METHODS` under its name and return it.

    Args:
        method (RepresentationMethod): The entry.
        replace (bool, optional): Allow replacing an entry of the same name.
            Defaults to ``False`` (a taken name raises ``ValueError``).

    Raises:
        TypeError: not an entry, a builder that is not callable, or settings that are
            not a :class:`~torchrl_r2.settings.MethodSettings` dataclass.
        ValueError: a taken name, a settings class without a ``name`` default, or networks that clash.

    Examples:
        >>> from dataclasses import dataclass
        >>> from torchrl_r2.settings import MethodSettings
        >>> @dataclass
        ... class PlainSettings(MethodSettings):
        ...     name: str = "plain"
        >>> method = register_method(RepresentationMethod(PlainSettings, "Plain", get_method("none").build_loss))
        >>> method.name, method_names()[-1]
        ('plain', 'plain')
        >>> METHODS.unregister("plain") is method
        True
    """
    return METHODS.register(method, replace=replace)


def get_method(name: str) -> RepresentationMethod:
    """The method registered as ``name``; an unknown name raises ``ValueError`` listing the known ones.

    Examples:
        >>> get_method("r2dreamer").title
        'R2-Dreamer'
        >>> get_method("barlow")
        Traceback (most recent call last):
        ...
        ValueError: model.method='barlow' is unknown; choose one of ('r2dreamer', ...).
    """
    return METHODS.get(name)


def method_names() -> tuple[str, ...]:
    """The registered method names, in registration order."""
    return METHODS.names()
