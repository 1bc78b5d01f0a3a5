"""The weights every world-model loss shares, and their registration as loss buffers.

:class:`WorldModelWeights` holds the coefficients of the terms that R2-Dreamer and
all its baselines have in common (``eq:world_loss``): reward, continue, dynamics
and representation weights, free bits and the KL's uniform mixture. It is
validated once, on construction, and every world-model loss takes it (or the
same names as keywords).

The losses keep their coefficients as buffers (:func:`register_coefficients`),
as TorchRL's ``LossModule.register_coeff_buffer`` does: they follow ``.to()``, a
CUDA graph reads their current value, and a name listed in the loss's
``_schedulable_buffers`` can be reassigned in place (``loss.lambda_reward =
0.5``) to schedule it. Unlike TorchRL's helper they are left out of the state
dict: the run's configuration owns them, so a checkpoint written before they were
buffers still loads, and resuming takes the weights from the configuration.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass

import torch
from torch import nn

from torchrl_r2.validation import check_number

__all__ = ["WorldModelWeights", "register_coefficients"]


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
        unimix (float, optional): Uniform mixture of the categoricals inside the
            KL, in ``[0, 1)`` (the latents are sampled with the RSSM's own mixture).
            Defaults to ``0.0``: the authors' KL of the raw logits; ``0.01`` gives
            DreamerV3's and TorchRL's KL of the unimix distributions.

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
    unimix: float = 0.0

    #: The weights that scale a loss term (the loss registers them as buffers).
    COEFFICIENTS = ("lambda_reward", "lambda_continue", "lambda_dynamic", "lambda_representation")

    def __post_init__(self) -> None:
        for name in (*self.COEFFICIENTS, "free_bits"):
            check_number(name, getattr(self, name), low=0)
        check_number("unimix", self.unimix)
        if not 0 <= self.unimix < 1:
            raise ValueError(f"unimix must be in [0, 1), got {self.unimix}.")

    @classmethod
    def merged(cls, weights: WorldModelWeights | None, overrides: Mapping[str, float], *, owner: str):
        """``weights`` (or the defaults) with ``overrides`` applied; unknown names raise ``TypeError``.

        Args:
            weights (WorldModelWeights or None): The base weights.
            overrides (mapping): Field name -> value, e.g. a loss's keyword arguments.
            owner (str): Who asks (starts the error message).

        Examples:
            >>> WorldModelWeights.merged(None, {"free_bits": 0.5}, owner="MyLoss").free_bits
            0.5
            >>> WorldModelWeights.merged(None, {"lambda_rewrd": 1.0}, owner="MyLoss")
            Traceback (most recent call last):
            ...
            TypeError: MyLoss got unknown keyword arguments ['lambda_rewrd']; the world-model weights are ['lambda_reward', 'lambda_continue', 'lambda_dynamic', 'lambda_representation', 'free_bits', 'unimix'].
        """
        names = [field.name for field in dataclasses.fields(cls)]
        unknown = sorted(set(overrides) - set(names))
        if unknown:
            raise TypeError(
                f"{owner} got unknown keyword arguments {unknown}; the world-model weights are {names}."
            )
        if weights is not None and not isinstance(weights, cls):
            raise TypeError(f"{owner}: weights must be a {cls.__name__}, got {type(weights).__name__}.")
        return dataclasses.replace(weights or cls(), **overrides)


def register_coefficients(module: nn.Module, **coefficients: float) -> None:
    """Register each scalar coefficient as a non-persistent buffer of ``module``.

    A buffer follows ``.to()`` and can be updated in place; non-persistent, it
    stays out of the state dict (see the module docstring). Validate the values
    first: this only converts them.

    Examples:
        >>> from torch import nn
        >>> module = nn.Module()
        >>> register_coefficients(module, lambda_barlow=0.05)
        >>> module.lambda_barlow.dtype, "lambda_barlow" in module.state_dict()
        (torch.float32, False)
    """
    for name, value in coefficients.items():
        module.register_buffer(name, torch.as_tensor(float(value)), persistent=False)
