"""Settings of the Dreamer-InfoNCE baseline (``model/method=infonce``)."""

from __future__ import annotations

from dataclasses import dataclass

from torchrl_r2.settings.method import MethodSettings

__all__ = ["InfoNCESettings"]


@dataclass
class InfoNCESettings(MethodSettings):
    """Settings of the InfoNCE term (``model/method=infonce``; Hydra ``model.method.*``).

    Args:
        name (str): ``"infonce"``.
        lambda_infonce (float): InfoNCE weight (of ``loss_model_infonce``). Defaults to ``1.0``.

    Examples:
        >>> from torchrl_r2.settings import InfoNCESettings
        >>> InfoNCESettings(lambda_infonce=float("nan"))
        Traceback (most recent call last):
        ...
        ValueError: InfoNCESettings.lambda_infonce must be finite, got nan.
    """

    name: str = "infonce"
    lambda_infonce: float = 1.0

    _non_negative = ("lambda_infonce",)
    loss_weights = {"loss_model_infonce": "lambda_infonce"}
