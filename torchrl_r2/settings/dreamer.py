"""Settings of the Dreamer baseline's decoder term (``model/method=dreamer``)."""

from __future__ import annotations

from dataclasses import dataclass

from torchrl_r2.settings.method import MethodSettings

__all__ = ["ReconstructionSettings"]


@dataclass
class ReconstructionSettings(MethodSettings):
    """Settings of Dreamer's decoder term (``model/method=dreamer``; Hydra ``model.method.*``).

    Args:
        name (str): ``"dreamer"``.
        lambda_reconstruction (float): Decoder weight (of ``loss_model_reco``). Defaults to ``1.0``.

    Examples:
        >>> from torchrl_r2.settings import ReconstructionSettings
        >>> ReconstructionSettings().lambda_reconstruction
        1.0
    """

    name: str = "dreamer"
    lambda_reconstruction: float = 1.0

    _non_negative = ("lambda_reconstruction",)
    loss_weights = {"loss_model_reco": "lambda_reconstruction"}
