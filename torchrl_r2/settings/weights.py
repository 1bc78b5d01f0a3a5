"""The loss weights: the shared rows of the learner's one loss-weight table, and the world-model losses' weights.

:class:`LossWeights` is ``model.loss_weights``: one field per ``loss_*`` entry that every
method's update returns (the world model's reward, continue, dynamics and representation
terms, the actor, the critic and the replay critic), named by that entry. With the
method's own rows (:meth:`MethodSettings.loss_weight_table
<torchrl_r2.settings.MethodSettings.loss_weight_table>`) it makes the table that
:meth:`~torchrl_r2.R2DreamerConfig.loss_weight_table` returns and the learner checks:
every ``loss_*`` entry of an update has exactly one weight (:func:`check_loss_weights`).

:class:`WorldModelWeights` is what every world-model loss takes (``weights=``, or the
same names as keywords, as TorchRL's ``DreamerV3ModelLoss`` does): the four shared
coefficients of ``eq:world_loss``, free bits and the KL's uniform mixture. Its
defaults are the only ones; :class:`LossWeights` reads them.

This module imports only :mod:`torchrl_r2.validation`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import ClassVar

from torchrl_r2.validation import check_fields, check_number

__all__ = ["LossWeights", "WorldModelWeights", "check_loss_weights"]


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
        >>> from torchrl_r2.settings import WorldModelWeights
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

    #: Each coefficient that scales a loss term (the loss registers it as a buffer) -> that term's entry.
    COEFFICIENTS: ClassVar[Mapping[str, str]] = {
        "lambda_reward": "loss_model_reward",
        "lambda_continue": "loss_model_continue",
        "lambda_dynamic": "loss_model_dynamic",
        "lambda_representation": "loss_model_representation",
    }
    #: TorchRL's keyword name -> ours, as the losses accept both.
    TORCHRL_NAMES: ClassVar[Mapping[str, str]] = {"unimix": "kl_unimix"}

    def __post_init__(self) -> None:
        for name in (*self.COEFFICIENTS, "free_bits"):
            check_number(name, getattr(self, name), low=0)
        check_number("kl_unimix", self.kl_unimix)
        if not 0 <= self.kl_unimix < 1:
            raise ValueError(f"kl_unimix must be in [0, 1), got {self.kl_unimix}.")

    @classmethod
    def from_table(cls, table: Mapping[str, float], *, free_bits: float, kl_unimix: float) -> WorldModelWeights:
        """The weights whose coefficients are the rows of a loss-weight table (:data:`COEFFICIENTS`).

        Examples:
            >>> table = {"loss_model_reward": 2.0, "loss_model_continue": 1.0, "loss_model_dynamic": 1.0,
            ...          "loss_model_representation": 0.1, "loss_actor": 1.0}
            >>> WorldModelWeights.from_table(table, free_bits=1.0, kl_unimix=0.0).lambda_reward
            2.0
        """
        coefficients = {name: table[entry] for name, entry in cls.COEFFICIENTS.items()}
        return cls(**coefficients, free_bits=free_bits, kl_unimix=kl_unimix)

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
            >>> WorldModelWeights.merged(None, {"lambda_rewrd": 1.0}, owner="MyLoss")  # doctest: +NORMALIZE_WHITESPACE
            Traceback (most recent call last):
            ...
            TypeError: MyLoss got unknown keyword arguments ['lambda_rewrd']; the world-model weights are
                ['lambda_reward', 'lambda_continue', 'lambda_dynamic', 'lambda_representation', 'free_bits',
                'kl_unimix', 'unimix'].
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


_DEFAULTS = WorldModelWeights()


@dataclass
class LossWeights:
    """The weight of each ``loss_*`` entry that every method's update returns (``model.loss_weights``).

    Each field is named by its entry; the method's own entries are weighed in its
    settings (``model.method``). A weight scales its term where the term is computed:
    the world-model terms inside the model loss (as :class:`WorldModelWeights`), the
    actor, critic and replay-critic terms in the learner's loss
    (:class:`~torchrl_r2.learner_loss.R2DreamerLoss`). Each must be ``>= 0`` and finite.

    Args:
        loss_model_reward (float): Reward NLL. Defaults to :class:`WorldModelWeights`'
            ``lambda_reward``.
        loss_model_continue (float): Continue NLL. Defaults to ``lambda_continue``'s.
        loss_model_dynamic (float): ``beta_dyn``. Defaults to ``lambda_dynamic``'s.
        loss_model_representation (float): ``beta_rep``. Defaults to ``lambda_representation``'s.
        loss_actor (float): The actor's loss. Defaults to ``1.0``.
        loss_value (float): The critic's loss on imagined returns. Defaults to ``1.0``.
        loss_replay_value (float): The critic's loss on replayed returns (TorchRL's
            ``replay_value_loss_weight``). Defaults to ``0.3``.

    Examples:
        >>> LossWeights().loss_model_representation, LossWeights(loss_replay_value=0.0).loss_replay_value
        (0.1, 0.0)
        >>> LossWeights(loss_actor=-1.0)
        Traceback (most recent call last):
        ...
        ValueError: model.loss_weights.loss_actor must be >= 0, got -1.0.
    """

    loss_model_reward: float = _DEFAULTS.lambda_reward
    loss_model_continue: float = _DEFAULTS.lambda_continue
    loss_model_dynamic: float = _DEFAULTS.lambda_dynamic
    loss_model_representation: float = _DEFAULTS.lambda_representation
    loss_actor: float = 1.0
    loss_value: float = 1.0
    loss_replay_value: float = 0.3

    def __post_init__(self) -> None:
        check_fields(self, prefix="model.loss_weights")
        for name, value in self.table().items():
            check_number(f"model.loss_weights.{name}", value, low=0)

    def table(self) -> dict[str, float]:
        """``loss_*`` entry -> weight, for every field."""
        return dataclasses.asdict(self)


def check_loss_weights(entries: Iterable[str], table: Mapping[str, float], *, owner: str) -> None:
    """Raise unless the ``loss_*`` entries of an update are exactly the rows of the loss-weight table.

    Every term must have one weight and every weight one term (dreamerv3 asserts the same of its
    ``loss_scales``): a term without a weight would be summed unweighted, a weight without a term
    would be a setting that does nothing.

    Args:
        entries (iterable of str): The update's keys; those starting with ``loss_`` are checked.
        table (mapping): The loss-weight table.
        owner (str): Who checks (starts the message).

    Examples:
        >>> check_loss_weights(["loss_a", "loss_b", "grad_norm"], {"loss_a": 1.0, "loss_b": 0.5}, owner="update")
        >>> check_loss_weights(["loss_a"], {"loss_a": 1.0, "loss_c": 2.0},
        ...                    owner="update")  # doctest: +NORMALIZE_WHITESPACE
        Traceback (most recent call last):
        ...
        ValueError: update: every loss_* entry needs exactly one weight in the loss-weight table; weights without a
            term: ['loss_c'].
    """
    losses = {entry for entry in entries if isinstance(entry, str) and entry.startswith("loss_")}
    missing, unused = sorted(losses - set(table)), sorted(set(table) - losses)
    if missing or unused:
        found = [f"terms without a weight: {missing}"] * bool(missing) + [f"weights without a term: {unused}"] * bool(
            unused
        )
        raise ValueError(
            f"{owner}: every loss_* entry needs exactly one weight in the loss-weight table; {'; '.join(found)}."
        )
