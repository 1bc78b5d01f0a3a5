"""Dreamer: the decoder baseline of the R2-Dreamer paper, on the shared world-model terms.

DreamerV3 with the authors' CNN decoder: the world model of R2-Dreamer, a decoder
in place of the projector, and a reconstruction term in place of Barlow Twins
(``r2dreamer-reference.md`` section 2.5). It subclasses
:class:`~torchrl_r2.objectives.DecoderFreeWorldModelLoss`, so its KL, reward and
continue terms are computed by the same code as R2-Dreamer's and the comparison of
the two differs only in the representation term.

Why not TorchRL's :class:`~torchrl.objectives.DreamerV3ModelLoss` (our Dreamer
baseline until the fidelity work): with the authors' KL of the raw logits
(``unimix=0``) its KL takes ``log(softmax)``, which turns an underflowed
probability (a logit gap above about 104 in float32) into NaN, and on vectors it
takes the symlog of the prediction as well as of the target, where the reference
compares the prediction with ``symlog(x)``. The losses have the same interface.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.objectives import symlog

from torchrl_r2.objectives.weights import register_coefficients
from torchrl_r2.objectives.world_model import DecoderFreeWorldModelLoss
from torchrl_r2.validation import check_number

__all__ = ["ReconstructionWorldModelLoss", "reconstruction_loss"]

#: Squared errors of vector reconstructions below this count as zero (the reference's symlog MSE).
VECTOR_ERROR_FLOOR = 1e-8


def reconstruction_loss(
    prediction: torch.Tensor, target: torch.Tensor, *, batch_dims: int = 2, symlog_target: bool = False
) -> torch.Tensor:
    """Squared reconstruction error summed over each observation, averaged over the batch.

    Images (``symlog_target=False``): ``sum_{C,H,W} (x_hat - x)^2`` with ``x`` the
    image in ``[0, 1]`` (``uint8 / 255``; a floating image is taken as it is) and
    ``x_hat`` the decoder's mean, no symlog. Vectors (``symlog_target=True``):
    ``sum_i (x_hat_i - symlog(x_i))^2``, where the decoder predicts in symlog space
    and squared errors below ``1e-8`` count as zero (their gradient too). Computed in
    at least float32.

    Args:
        prediction (torch.Tensor): ``[*batch, *obs]`` decoder output.
        target (torch.Tensor): ``[*batch, *obs]`` observation.
        batch_dims (int, optional): Leading dimensions averaged over. Defaults to
            ``2`` (``[B, T]``).
        symlog_target (bool, optional): Vector observations. Defaults to ``False``.

    Returns:
        The scalar loss.

    Examples:
        >>> import torch
        >>> from torchrl_r2.objectives.reconstruction import reconstruction_loss
        >>> target = torch.full((2, 3, 1, 2, 2), 255, dtype=torch.uint8)
        >>> float(reconstruction_loss(torch.zeros(2, 3, 1, 2, 2), target))  # 4 pixels, each off by 1
        4.0
        >>> float(reconstruction_loss(torch.tensor([[1e-5, 1.0]]), torch.zeros(1, 2), batch_dims=1,
        ...                           symlog_target=True))  # 1e-10 is below the floor
        1.0
    """
    if prediction.shape != target.shape:
        raise ValueError(
            "reconstruction_loss needs the prediction and the observation in one shape; got "
            f"prediction {tuple(prediction.shape)} and target {tuple(target.shape)}."
        )
    dtype = torch.promote_types(prediction.dtype, torch.float32)
    if symlog_target:
        error = (prediction.to(dtype) - symlog(target.to(dtype))).square()
        error = torch.where(error < VECTOR_ERROR_FLOOR, 0.0, error)
    else:
        image = target.to(dtype) / 255.0 if not target.is_floating_point() else target.to(dtype)
        error = (prediction.to(dtype) - image).square()
    # (*batch,) per observation, then the mean over the batch
    return error.flatten(batch_dims).sum(-1).mean()


class ReconstructionWorldModelLoss(DecoderFreeWorldModelLoss):
    """DreamerV3 world-model loss with a decoder (the paper's "Dreamer" baseline).

    ``lambda_reconstruction * L_rec`` + reward and continue NLL + ``beta_dyn * L_dyn``
    + ``beta_rep * L_rep``, with ``L_rec`` :func:`reconstruction_loss` of the
    decoder's output ``("next", reco_pixels)`` against the observation
    ``("next", pixels)``. The decoder reads the posterior state and belief, so the
    term trains the decoder, the RSSM and, through the posterior, the encoder.

    Args:
        world_model (TensorDictModuleBase): Writes, under ``"next"``,
            ``encoded_latents``, ``reco_pixels`` (the observation's shape),
            ``prior_logits`` / ``posterior_logits`` ``[B, T, S, K]``,
            ``reward_logits`` ``[B, T, 255]`` and ``continue_pred`` ``[B, T, 1]``
            (:func:`torchrl_r2.make_world_model` with ``rep_loss="dreamer"``).
        lambda_reconstruction (float, optional): Weight of ``L_rec``. Defaults to ``1.0``.
        symlog_target (bool, optional): Vector observations, compared in symlog
            space; ``False`` for images in ``[0, 1]``. Defaults to ``False``.
        **kwargs: ``weights``, ``num_reward_bins``, ``detach_output`` and the
            :class:`~torchrl_r2.objectives.WorldModelWeights` fields by name: see
            :class:`~torchrl_r2.objectives.DecoderFreeWorldModelLoss`.

    Returns (from ``forward``): ``(losses, posterior)``. ``losses`` holds the
    scalars ``loss_model_reco`` (TorchRL's name), ``loss_model_reward``,
    ``loss_model_continue``, ``loss_model_dynamic``, ``loss_model_representation``
    and the diagnostics ``kl_dynamic``, ``kl_representation``.

    Examples:
        >>> from torchrl_r2 import R2DreamerConfig, make_world_model, make_sample
        >>> from torchrl_r2.objectives import ReconstructionWorldModelLoss
        >>> cfg = R2DreamerConfig(size="tiny", rep_loss="dreamer")
        >>> loss = ReconstructionWorldModelLoss(make_world_model(cfg, action_dim=2))
        >>> losses, posterior = loss(make_sample(cfg, action_dim=2, batch=2, length=4))
        >>> losses["loss_model_reco"].shape, posterior["next", "reco_pixels"].shape
        (torch.Size([]), torch.Size([2, 4, 3, 64, 64]))
    """

    @dataclass
    class _AcceptedKeys(DecoderFreeWorldModelLoss._AcceptedKeys):
        """The keys of :class:`~torchrl_r2.objectives.DecoderFreeWorldModelLoss`, plus:

        Attributes:
            reco_pixels (NestedKey): Decoder output, shaped as the observation,
                under ``"next"``. Defaults to ``"reco_pixels"``.
        """

        reco_pixels: NestedKey = "reco_pixels"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    representation_keys = ("loss_model_reco",)

    _schedulable_buffers = frozenset({"lambda_reconstruction"})

    def __init__(
        self,
        world_model: TensorDictModuleBase,
        *,
        lambda_reconstruction: float = 1.0,
        symlog_target: bool = False,
        **kwargs,
    ):
        super().__init__(world_model, **kwargs)
        check_number("lambda_reconstruction", lambda_reconstruction, low=0)
        register_coefficients(self, lambda_reconstruction=lambda_reconstruction)
        self.symlog_target = bool(symlog_target)

    def _representation(self, output: TensorDictBase) -> dict[str, torch.Tensor]:
        # (B, T, *obs) each
        prediction, target = self._get(output, "reco_pixels"), self._get(output, "pixels")
        reconstruction = reconstruction_loss(prediction, target, symlog_target=self.symlog_target)
        return {"loss_model_reco": self.lambda_reconstruction * reconstruction}
