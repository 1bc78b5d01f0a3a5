"""The weights of the world-model losses as loss buffers.

:class:`~torchrl_r2.settings.WorldModelWeights` holds the
coefficients every world-model loss shares; it lives in :mod:`torchrl_r2.settings`,
with the learner's loss-weight table (:class:`~torchrl_r2.settings.LossWeights`).

The losses keep their coefficients as buffers (:func:`register_coefficients`),
as TorchRL's ``LossModule.register_coeff_buffer`` does: they follow ``.to()``, a
CUDA graph reads their current value, and a name listed in the loss's
``_schedulable_buffers`` can be reassigned in place (``loss.lambda_reward =
0.5``) to schedule it. Unlike TorchRL's helper they are left out of the state
dict: the run's configuration owns them, so a checkpoint written before they were
buffers still loads, and resuming takes the weights from the configuration.
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["register_coefficients"]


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
