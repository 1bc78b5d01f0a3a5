"""The base of every representation method's settings: the object that ``model.method`` holds.

A method's settings are a dataclass subclassing :class:`MethodSettings`: its ``name``
field names the method (``"r2dreamer"``), every other field is one of the method's
settings with its default, the only place that default is written. The losses take it
as ``settings=`` and fall back on its defaults; :class:`~torchrl_r2.R2DreamerConfig`
holds the selected one as ``method`` (the Hydra recipe's config group ``model/method``,
one option per registered method: ``model/method=dreamer``, ``model.method.<field>``).

This module imports only :mod:`torchrl_r2.validation`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import MISSING, dataclass
from typing import Any, ClassVar, TypeVar

from torchrl_r2.validation import check_fields, check_number

__all__ = ["MethodSettings"]

_Settings = TypeVar("_Settings", bound="MethodSettings")


@dataclass
class MethodSettings:
    """Base of one representation method's settings (a dataclass): checked on construction and by :meth:`validate`.

    Args:
        name (str): The method these settings belong to (``model.method.name``);
            each subclass gives its method's name as the default, and another value raises.

    Subclasses list the fields that must be ``>= 0`` (``_non_negative``), ``> 0``
    (``_positive``) and ``>= 1`` (``_at_least_one``), and map each ``loss_*`` entry that
    their loss returns to the field that weighs it (``loss_weights``: the method's rows
    of the learner's loss-weight table, :meth:`~torchrl_r2.R2DreamerConfig.loss_weight_table`).
    The field types are checked first (an ``int`` field refuses ``2.5``). Errors name
    ``Class.field`` and the value.

    Examples:
        >>> from dataclasses import dataclass
        >>> @dataclass
        ... class ToySettings(MethodSettings):
        ...     name: str = "toy"
        ...     lambda_toy: float = 0.1
        ...     _non_negative = ("lambda_toy",)
        ...     loss_weights = {"loss_model_toy": "lambda_toy"}
        >>> ToySettings(lambda_toy=-1.0)
        Traceback (most recent call last):
        ...
        ValueError: ToySettings.lambda_toy must be >= 0, got -1.0.
        >>> ToySettings.merged(None, lambda_toy=0.5, owner="ToyLoss").lambda_toy
        0.5
        >>> ToySettings(name="other")
        Traceback (most recent call last):
        ...
        ValueError: ToySettings.name is the method's name, 'toy'; got 'other'.
    """

    name: str

    _non_negative: ClassVar[tuple[str, ...]] = ()
    _positive: ClassVar[tuple[str, ...]] = ()
    _at_least_one: ClassVar[tuple[str, ...]] = ()
    #: ``loss_*`` entry of the method's loss -> the field of these settings that weighs it.
    loss_weights: ClassVar[Mapping[str, str]] = {}

    def __post_init__(self) -> None:
        self.validate()

    @classmethod
    def method_name(cls) -> str:
        """The method's name: the default of ``name`` (``""`` on a class that gives none).

        Examples:
            >>> from torchrl_r2.settings import DreamerProSettings
            >>> DreamerProSettings.method_name()
            'dreamerpro'
        """
        default = next(f.default for f in dataclasses.fields(cls) if f.name == "name")
        return "" if default is MISSING else default

    def validate(self) -> None:
        """Types, then ranges; one error naming ``Class.field`` and the value (NaN and inf refused)."""
        check_fields(self)
        if self.name != self.method_name():
            raise ValueError(
                f"{type(self).__name__}.name is the method's name, {self.method_name()!r}; got {self.name!r}."
            )
        rules = ((self._non_negative, 0, False), (self._positive, 0, True), (self._at_least_one, 1, False))
        for names, low, strict in rules:
            for name in names:
                check_number(f"{type(self).__name__}.{name}", getattr(self, name), low=low, strict=strict)

    def loss_weight_table(self) -> dict[str, float]:
        """The method's rows of the loss-weight table: ``loss_*`` entry -> its weight in these settings.

        Examples:
            >>> from torchrl_r2.settings import BarlowTwinsSettings
            >>> BarlowTwinsSettings(lambda_barlow=0.1).loss_weight_table()
            {'loss_model_barlow': 0.1}
        """
        return {entry: getattr(self, field) for entry, field in self.loss_weights.items()}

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

        ``name`` may be left out; given, it must be the method's.

        Examples:
            >>> from torchrl_r2.settings import InfoNCESettings
            >>> InfoNCESettings.from_mapping({"lambda_infnce": 2.0}, owner="model.method")
            Traceback (most recent call last):
            ...
            TypeError: model.method (infonce) has no field 'lambda_infnce'; its fields are ['name', 'lambda_infonce'].
        """
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(values) - set(names))
        if unknown:
            raise TypeError(f"{owner} ({cls.method_name()}) has no field {unknown[0]!r}; its fields are {names}.")
        return cls(**values)
