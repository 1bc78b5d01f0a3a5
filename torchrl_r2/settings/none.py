"""Settings of Dreamer without decoder (``model/method=none``): the method's name, and nothing else."""

from __future__ import annotations

from dataclasses import dataclass

from torchrl_r2.settings.method import MethodSettings

__all__ = ["NoRepresentationSettings"]


@dataclass
class NoRepresentationSettings(MethodSettings):
    """Settings of the paper's "Dreamer without decoder" (``model/method=none``): no representation term.

    Args:
        name (str): ``"none"``.

    Examples:
        >>> from torchrl_r2.settings import NoRepresentationSettings
        >>> NoRepresentationSettings(), NoRepresentationSettings().loss_weight_table()
        (NoRepresentationSettings(name='none'), {})
    """

    name: str = "none"
