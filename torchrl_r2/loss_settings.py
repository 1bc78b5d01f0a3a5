"""Settings of the world-model losses: the weights every method shares, and the base of each method's own.

:class:`WorldModelWeights` holds the coefficients of the terms that R2-Dreamer and
all its baselines have in common (``eq:world_loss``): reward, continue, dynamics
and representation weights, free bits and the KL's uniform mixture. Every
world-model loss takes it (``weights=``), or the same names as keywords.

:class:`MethodSettings` is the base of the settings dataclass of one
representation method (``BarlowTwinsConfig``, ``DreamerProConfig``, ...): it is
checked on construction, and the method's loss takes it as ``settings=``. Each such
dataclass sits next to its loss, which takes its defaults from it, and its method's
registry entry (:class:`~torchrl_r2.methods.RepresentationMethod`) makes it a
nested field of :class:`~torchrl_r2.R2DreamerConfig` (Hydra ``model.<settings_name>.*``).

This module imports only :mod:`torchrl_r2.validation`, so that the config, the
registry and the losses can all build on it without importing each other.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

from torchrl_r2.validation import check_fields, check_number

__all__ = ["MethodSettings", "WorldModelWeights"]

_Settings = TypeVar("_Settings", bound="MethodSettings")


@dataclass(frozen=True)
class WorldModelWeights:
    """Weights of the shared world-model terms (``eq:world_loss``, ``eq:loss_components``).

    Every number must be finite (NaN and inf are refused); the error names the
    field and the value.

    Args:
        lambda_reward (float, optional): Reward NLL weight. Defaults to ``1.0``.
        lambda_continue (float, optional): Continue NLL weight. Defaults to ``1.0``.
        lambda_dynamic (float, optional): ``beta_dyn``. Defaults to ``1.0``.
        lambda_representation (float, optional): ``beta_rep``. Defaults to ``0.1``.
        free_bits (float, optional): Lower clip of each KL summed over the
            categoricals, per step. Defaults to ``1.0``.
        kl_unimix (float, optional): Uniform mixture of the categoricals inside the
            KL, in ``[0, 1)`` (``R2DreamerConfig.kl_unimix``; the latents are sampled
            with the RSSM's own mixture, ``R2DreamerConfig.unimix``). TorchRL's losses
            call it ``unimix``, and so do the keyword arguments of ours. Defaults to
            ``0.0``: the authors' KL of the raw logits; ``0.01`` gives DreamerV3's and
            TorchRL's KL of the unimix distributions.

    Examples:
        >>> from torchrl_r2.objectives import WorldModelWeights
        >>> WorldModelWeights(lambda_representation=0.5).lambda_representation
        0.5
        >>> WorldModelWeights(lambda_reward=float("nan"))
        Traceback (most recent call last):
        ...
        ValueError: lambda_reward must be >= 0, got nan.
    """

    lambda_reward: float = 1.0
    lambda_continue: float = 1.0
    lambda_dynamic: float = 1.0
    lambda_representation: float = 0.1
    free_bits: float = 1.0
    kl_unimix: float = 0.0

    #: The weights that scale a loss term (the loss registers them as buffers).
    COEFFICIENTS = ("lambda_reward", "lambda_continue", "lambda_dynamic", "lambda_representation")
    #: TorchRL's keyword name -> ours, as the losses accept both.
    TORCHRL_NAMES = {"unimix": "kl_unimix"}

    def __post_init__(self) -> None:
        for name in (*self.COEFFICIENTS, "free_bits"):
            check_number(name, getattr(self, name), low=0)
        check_number("kl_unimix", self.kl_unimix)
        if not 0 <= self.kl_unimix < 1:
            raise ValueError(f"kl_unimix must be in [0, 1), got {self.kl_unimix}.")

    @classmethod
    def merged(cls, weights: WorldModelWeights | None, overrides: Mapping[str, float], *, owner: str):
        """``weights`` (or the defaults) with ``overrides`` applied; unknown names raise ``TypeError``.

        Args:
            weights (WorldModelWeights or None): The base weights.
            overrides (mapping): Field name (or TorchRL's ``unimix``) -> value, e.g. a loss's keywords.
            owner (str): Who asks (starts the error message).

        Examples:
            >>> WorldModelWeights.merged(None, {"free_bits": 0.5, "unimix": 0.01}, owner="MyLoss").kl_unimix
            0.01
            >>> WorldModelWeights.merged(None, {"lambda_rewrd": 1.0}, owner="MyLoss")
            Traceback (most recent call last):
            ...
            TypeError: MyLoss got unknown keyword arguments ['lambda_rewrd']; the world-model weights are ['lambda_reward', 'lambda_continue', 'lambda_dynamic', 'lambda_representation', 'free_bits', 'kl_unimix', 'unimix'].
        """
        names = [field.name for field in dataclasses.fields(cls)]
        unknown = sorted(set(overrides) - set(names) - set(cls.TORCHRL_NAMES))
        if unknown:
            raise TypeError(
                f"{owner} got unknown keyword arguments {unknown}; the world-model weights are "
                f"{names + list(cls.TORCHRL_NAMES)}."
            )
        both = [name for name, ours in cls.TORCHRL_NAMES.items() if name in overrides and ours in overrides]
        if both:
            raise TypeError(f"{owner}: {both[0]} is TorchRL's name of {cls.TORCHRL_NAMES[both[0]]}; give one.")
        if weights is not None and not isinstance(weights, cls):
            raise TypeError(f"{owner}: weights must be a {cls.__name__}, got {type(weights).__name__}.")
        changes = {cls.TORCHRL_NAMES.get(name, name): value for name, value in overrides.items()}
        return dataclasses.replace(weights or cls(), **changes)


class MethodSettings:
    """Base of one representation method's settings (a dataclass): checked on construction and by :meth:`validate`.

    Subclasses list the fields that must be ``>= 0`` (``_non_negative``), ``> 0``
    (``_positive``) and ``>= 1`` (``_at_least_one``); the field types are checked
    first (an ``int`` field refuses ``2.5``). Errors name ``Class.field`` and the value.

    Examples:
        >>> from dataclasses import dataclass
        >>> @dataclass
        ... class ToySettings(MethodSettings):
        ...     temperature: float = 0.1
        ...     _positive = ("temperature",)
        >>> ToySettings(temperature=0.0)
        Traceback (most recent call last):
        ...
        ValueError: ToySettings.temperature must be > 0, got 0.0.
        >>> ToySettings.merged(None, temperature=0.5, owner="ToyLoss").temperature
        0.5
    """

    _non_negative: tuple[str, ...] = ()
    _positive: tuple[str, ...] = ()
    _at_least_one: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Types, then ranges; one error naming ``Class.field`` and the value (NaN and inf refused)."""
        check_fields(self)
        rules = ((self._non_negative, 0, False), (self._positive, 0, True), (self._at_least_one, 1, False))
        for names, low, strict in rules:
            for name in names:
                check_number(f"{type(self).__name__}.{name}", getattr(self, name), low=low, strict=strict)

    @classmethod
    def merged(cls: type[_Settings], settings: _Settings | None, *, owner: str, **overrides: Any) -> _Settings:
        """``settings`` (or the defaults) with the ``overrides`` that are not ``None``; validated.

        A loss calls it with its keyword arguments, which default to ``None`` ("the
        settings' value"), so that each default is written once, in the dataclass.

        Args:
            settings (MethodSettings or None): The base settings, an instance of ``cls``.
            owner (str): Who asks (starts the error message).
            **overrides: Fields of ``cls`` by name; ``None`` keeps the base value.
        """
        if settings is not None and not isinstance(settings, cls):
            raise TypeError(f"{owner}: settings must be a {cls.__name__}, got {type(settings).__name__}.")
        changes = {name: value for name, value in overrides.items() if value is not None}
        return dataclasses.replace(settings if settings is not None else cls(), **changes)

    @classmethod
    def from_mapping(cls: type[_Settings], values: Mapping, *, owner: str) -> _Settings:
        """The settings from a mapping of their fields (a saved config, a Hydra node); unknown names raise.

        Examples:
            >>> from torchrl_r2.objectives import InfoNCEConfig
            >>> InfoNCEConfig.from_mapping({"lambda_infnce": 2.0}, owner="R2DreamerConfig.infonce")
            Traceback (most recent call last):
            ...
            TypeError: R2DreamerConfig.infonce has no field 'lambda_infnce'; its fields are ['lambda_infonce'].
        """
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(values) - set(names))
        if unknown:
            raise TypeError(f"{owner} has no field {unknown[0]!r}; its fields are {names}.")
        return cls(**values)
