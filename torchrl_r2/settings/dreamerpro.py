"""Settings of the DreamerPro baseline (``model/method=dreamerpro``)."""

from __future__ import annotations

from dataclasses import dataclass

from torchrl_r2.settings.method import MethodSettings

__all__ = ["DreamerProSettings"]


@dataclass
class DreamerProSettings(MethodSettings):
    """Settings of DreamerPro (``model/method=dreamerpro``; Hydra ``model.method.*``).

    The loss reads the weights, the Sinkhorn, freeze, shift and warm-up settings; the
    prototype heads ``num_prototypes`` and ``prototype_dim``; the
    :class:`~torchrl_r2.objectives.DreamerProUpdater` ``target_encoder_tau``. The
    functions of :mod:`torchrl_r2.objectives.functional` take their defaults from here.

    Args:
        name (str): ``"dreamerpro"``.
        lambda_swav (float): The SwAV term between two augmented views (``loss_model_swav``).
            Defaults to ``1.0``.
        lambda_temporal (float): The temporal term (latent state predicts the
            prototype assignment of its frame; ``loss_model_temporal``). Defaults to ``1.0``.
        lambda_norm (float): The penalty on projection norms away from 1
            (``loss_model_norm``). Defaults to ``1.0``.
        num_prototypes (int): Prototypes ``P``. Defaults to ``2500``.
        prototype_dim (int): Size of the prototype space. Defaults to ``32``.
        temperature (float): Softmax temperature of the prototype scores.
            Defaults to ``0.1``.
        sinkhorn_eps (float): Entropic regularisation of Sinkhorn-Knopp.
            Defaults to ``0.05``.
        sinkhorn_iterations (int): Sinkhorn-Knopp rounds. Defaults to ``3``.
        freeze_prototypes_updates (int): Updates during which the prototypes get
            no gradient. Defaults to ``10_000``.
        target_encoder_tau (float): EMA fraction of the target encoder and
            projection per update, in ``(0, 1]``. Defaults to ``0.05``.
        shift (int): Maximum random shift (pixels) of the augmented views, one
            shift per sequence. Defaults to ``3``.
        warm_up (int): First steps of each sequence left out of the SwAV and
            temporal terms. Defaults to ``1``.

    Examples:
        >>> from torchrl_r2.settings import DreamerProSettings
        >>> DreamerProSettings(num_prototypes=64).num_prototypes
        64
        >>> DreamerProSettings(target_encoder_tau=0.0)
        Traceback (most recent call last):
        ...
        ValueError: DreamerProSettings.target_encoder_tau must be in (0, 1], got 0.0.
    """

    name: str = "dreamerpro"
    lambda_swav: float = 1.0
    lambda_temporal: float = 1.0
    lambda_norm: float = 1.0
    num_prototypes: int = 2500
    prototype_dim: int = 32
    temperature: float = 0.1
    sinkhorn_eps: float = 0.05
    sinkhorn_iterations: int = 3
    freeze_prototypes_updates: int = 10_000
    target_encoder_tau: float = 0.05
    shift: int = 3
    warm_up: int = 1

    _non_negative = ("lambda_swav", "lambda_temporal", "lambda_norm", "freeze_prototypes_updates", "shift", "warm_up")
    _positive = ("temperature", "sinkhorn_eps")
    _at_least_one = ("num_prototypes", "prototype_dim", "sinkhorn_iterations")
    loss_weights = {
        "loss_model_swav": "lambda_swav",
        "loss_model_temporal": "lambda_temporal",
        "loss_model_norm": "lambda_norm",
    }

    def validate(self) -> None:
        super().validate()
        if not 0 < self.target_encoder_tau <= 1:
            raise ValueError(f"DreamerProSettings.target_encoder_tau must be in (0, 1], got {self.target_encoder_tau}.")
