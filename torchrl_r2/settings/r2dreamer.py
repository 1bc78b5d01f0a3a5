"""Settings of R2-Dreamer's Barlow Twins term (``model/method=r2dreamer``, the default)."""

from __future__ import annotations

from dataclasses import dataclass

from torchrl_r2.settings.method import MethodSettings

__all__ = ["BarlowTwinsSettings"]


@dataclass
class BarlowTwinsSettings(MethodSettings):
    """Settings of R2-Dreamer (``model/method=r2dreamer``; Hydra ``model.method.*``).

    The one source of these defaults: :class:`~torchrl_r2.objectives.BarlowTwinsWorldModelLoss`,
    :class:`~torchrl_r2.objectives.BarlowTwinsLoss` and the functions of
    :mod:`torchrl_r2.objectives.functional` read them.

    Args:
        name (str): ``"r2dreamer"``.
        lambda_barlow (float): Barlow Twins weight ``beta_BT`` (of ``loss_model_barlow``).
            Defaults to ``0.05``.
        redundancy_weight (float): Barlow Twins ``alpha``. Defaults to ``5e-4``.
        eps (float): Standardisation epsilon. Defaults to ``1e-5`` (paper; the
            authors' code uses ``1e-8``).

    Examples:
        >>> from torchrl_r2.settings import BarlowTwinsSettings
        >>> BarlowTwinsSettings(lambda_barlow=-1.0)
        Traceback (most recent call last):
        ...
        ValueError: BarlowTwinsSettings.lambda_barlow must be >= 0, got -1.0.
    """

    name: str = "r2dreamer"
    lambda_barlow: float = 0.05
    redundancy_weight: float = 5e-4
    eps: float = 1e-5

    _non_negative = ("lambda_barlow", "redundancy_weight")
    _positive = ("eps",)
    loss_weights = {"loss_model_barlow": "lambda_barlow"}
