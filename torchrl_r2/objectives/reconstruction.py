"""Dreamer: the decoder baseline of the R2-Dreamer paper, on the shared world-model terms.

DreamerV3 with the authors' CNN decoder: the world model of R2-Dreamer, a decoder
in place of the projector, and a reconstruction term in place of Barlow Twins
(the authors' ``rep_loss=dreamer``, ``ConvDecoder`` in their ``networks.py``). It subclasses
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

from torchrl_r2.objectives.decoder_free import DecoderFreeWorldModelLoss
from torchrl_r2.objectives.weights import register_coefficients
from torchrl_r2.objectives.world_model_checks import get_entry
from torchrl_r2.settings import ReconstructionSettings
from torchrl_r2.validation import check_number

__all__ = ["ReconstructionWorldModelLoss", "reconstruction_loss"]

#: Squared errors of vector reconstructions below this count as zero (the reference's symlog MSE).
VECTOR_ERROR_FLOOR = 1e-8


def reconstruction_loss(
    prediction: torch.Tensor,
    target: torch.Tensor,
    *,
    batch_dims: int = 2,
    symlog_target: bool = False,
    reco_symlog: bool | None = None,
    reco_loss: str = "l2",
    global_average: bool = False,
) -> torch.Tensor:
    """Squared reconstruction error summed over each observation, averaged over the batch.

    Images (``symlog_target=False``): ``sum_{C,H,W} (x_hat - x)^2`` with ``x`` the
    image in ``[0, 1]`` (``uint8 / 255``; a floating image is taken as it is) and
    ``x_hat`` the decoder's mean, no symlog. Vectors (``symlog_target=True``):
    ``sum_i (x_hat_i - symlog(x_i))^2``, where the decoder predicts in symlog space
    and squared errors below ``1e-8`` count as zero (their gradient too). Computed in
    at least float32.

    TorchRL's ``DreamerV3ModelLoss`` settings, with its meaning: ``reco_symlog=True``
    compares ``symlog(x_hat)`` with ``symlog(x)`` (no floor), ``reco_symlog=False``
    is the image rule above for any observation; ``reco_loss="l1"`` takes absolute
    errors; ``global_average=True`` averages over every element instead of summing
    over each observation.

    Args:
        prediction (torch.Tensor): ``[*batch, *obs]`` decoder output.
        target (torch.Tensor): ``[*batch, *obs]`` observation.
        batch_dims (int, optional): Leading dimensions averaged over. Defaults to
            ``2`` (``[B, T]``).
        symlog_target (bool, optional): Vector observations. Defaults to ``False``.
        reco_symlog (bool, optional): TorchRL's symlog switch; ``None`` (the
            default) leaves the choice to ``symlog_target``.
        reco_loss (str, optional): ``"l2"`` or ``"l1"``. Defaults to ``"l2"``.
        global_average (bool, optional): Mean over every element. Defaults to ``False``.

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
        >>> float(reconstruction_loss(torch.zeros(2, 3, 1, 2, 2), target, reco_loss="l1", global_average=True))
        1.0
    """
    if prediction.shape != target.shape:
        raise ValueError(
            "reconstruction_loss needs the prediction and the observation in one shape; got "
            f"prediction {tuple(prediction.shape)} and target {tuple(target.shape)}."
        )
    if symlog_target and reco_symlog is not None:
        raise ValueError(
            "reconstruction_loss: symlog_target (ours, a symlog target only) and reco_symlog (TorchRL's, "
            f"symlog of both) are two rules; got symlog_target=True and reco_symlog={reco_symlog}."
        )
    if reco_loss not in ("l1", "l2"):
        raise ValueError(f"reco_loss must be 'l1' or 'l2', got {reco_loss!r}.")
    dtype = torch.promote_types(prediction.dtype, torch.float32)
    if reco_symlog:
        error = symlog(prediction.to(dtype)) - symlog(target.to(dtype))
    elif symlog_target:
        error = prediction.to(dtype) - symlog(target.to(dtype))
    else:
        image = target.to(dtype) / 255.0 if not target.is_floating_point() else target.to(dtype)
        error = prediction.to(dtype) - image
    distance = error.square() if reco_loss == "l2" else error.abs()
    if symlog_target:
        distance = torch.where(distance < VECTOR_ERROR_FLOOR, 0.0, distance)
    if global_average:
        return distance.mean()
    # (*batch,) per observation, then the mean over the batch
    return distance.flatten(batch_dims).sum(-1).mean()


class ReconstructionWorldModelLoss(DecoderFreeWorldModelLoss):
    """DreamerV3 world-model loss with a decoder (the paper's "Dreamer" baseline).

    ``lambda_reconstruction * L_rec`` + reward and continue NLL + ``beta_dyn * L_dyn``
    + ``beta_rep * L_rep``, with ``L_rec`` :func:`reconstruction_loss` of the
    decoder's output ``("next", reco_pixels)`` against the observation
    ``("next", pixels)``. The decoder reads the posterior state and belief, so the
    term trains the decoder, the RSSM and, through the posterior, the encoder.
    Lists of keys in ``pixels`` and ``reco_pixels`` (paired in order) give one term
    per observation, summed, as in TorchRL.

    Args:
        world_model (TensorDictModuleBase): Writes, under ``"next"``,
            ``encoded_latents``, ``reco_pixels`` (the observation's shape),
            ``prior_logits`` / ``posterior_logits`` ``[B, T, S, K]``,
            ``reward_logits`` ``[B, T, 255]`` and ``continue_pred`` ``[B, T, 1]``
            (:func:`torchrl_r2.make_world_model` with ``method="dreamer"``).
        settings (ReconstructionSettings, optional): The term's settings. Defaults to
            ``ReconstructionSettings()``, where the default is written.
        lambda_reconstruction (float, optional): Weight of ``L_rec``, over ``settings``.
        symlog_target (bool, optional): Vector observations, compared in symlog
            space; ``False`` for images in ``[0, 1]``. Defaults to ``False``.
        lambda_reco (float, optional): TorchRL's name of ``lambda_reconstruction``
            (give one of the two).
        reco_loss (str, optional): TorchRL's distance, ``"l2"`` or ``"l1"``.
            Defaults to ``"l2"``.
        reco_symlog (bool or list of bool, optional): TorchRL's symlog of both the
            prediction and the target (``True``), or neither (``False``); a list
            sets it per observation key. Defaults to ``None``: ``symlog_target``
            decides (the authors' rule; TorchRL's default is ``True``, which
            :meth:`with_torchrl_defaults` gives).
        global_average (bool, optional): TorchRL's mean over every element in place
            of the sum over each observation. Defaults to ``False``.
        **kwargs: ``weights``, ``num_reward_bins``, ``detach_output``, the
            :class:`~torchrl_r2.settings.WorldModelWeights` fields by name and
            TorchRL's other ``DreamerV3ModelLoss`` arguments: see
            :class:`~torchrl_r2.objectives.DecoderFreeWorldModelLoss`.

    Returns (from ``forward``): ``(losses, posterior)``. ``losses`` holds the
    ``[1]`` entries ``loss_model_reco`` (TorchRL's name), ``loss_model_reward``,
    ``loss_model_continue``, ``loss_model_dynamic``, ``loss_model_representation``
    and the diagnostics ``kl_dynamic``, ``kl_representation``.

    Examples:
        >>> from torchrl_r2 import R2DreamerConfig, make_world_model, make_sample
        >>> from torchrl_r2.objectives import ReconstructionWorldModelLoss
        >>> cfg = R2DreamerConfig(size="tiny", method="dreamer")
        >>> loss = ReconstructionWorldModelLoss(make_world_model(cfg, action_dim=2))
        >>> losses, posterior = loss(make_sample(cfg, action_dim=2, batch=2, length=4))
        >>> losses["loss_model_reco"].shape, posterior["next", "reco_pixels"].shape
        (torch.Size([1]), torch.Size([2, 4, 3, 64, 64]))
    """

    @dataclass
    class _AcceptedKeys(DecoderFreeWorldModelLoss._AcceptedKeys):
        """The keys of :class:`~torchrl_r2.objectives.DecoderFreeWorldModelLoss`, plus:

        Attributes:
            reco_pixels (NestedKey or list of NestedKey): Decoder output, shaped as
                the observation, under ``"next"``; a list pairs with ``pixels``.
                Defaults to ``"reco_pixels"``.
        """

        reco_pixels: NestedKey | list[NestedKey] = "reco_pixels"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    representation_keys = ("loss_model_reco",)
    _refused_keys = {}

    _schedulable_buffers = frozenset({"lambda_reconstruction"})
    TORCHRL_DEFAULTS = {**DecoderFreeWorldModelLoss.TORCHRL_DEFAULTS, "reco_symlog": True}

    def __init__(
        self,
        world_model: TensorDictModuleBase,
        *,
        settings: ReconstructionSettings | None = None,
        lambda_reconstruction: float | None = None,
        symlog_target: bool = False,
        lambda_reco: float | None = None,
        reco_loss: str = "l2",
        reco_symlog: bool | list[bool] | None = None,
        global_average: bool = False,
        **kwargs,
    ):
        super().__init__(world_model, **kwargs)
        if lambda_reco is not None and lambda_reconstruction is not None:
            raise ValueError(
                "ReconstructionWorldModelLoss: lambda_reco is TorchRL's name of lambda_reconstruction; "
                f"give one, got lambda_reconstruction={lambda_reconstruction} and lambda_reco={lambda_reco}."
            )
        if lambda_reco is not None:
            check_number("lambda_reco", lambda_reco, low=0)
        settings = ReconstructionSettings.merged(
            settings,
            lambda_reconstruction=lambda_reconstruction if lambda_reco is None else lambda_reco,
            owner=type(self).__name__,
        )
        symlogs = reco_symlog if isinstance(reco_symlog, list) else [reco_symlog]
        if not all(value is None or isinstance(value, bool) for value in symlogs):
            raise TypeError(f"reco_symlog must be a bool or a list of bools, got {reco_symlog!r}.")
        if symlog_target and reco_symlog is not None:
            raise ValueError(
                "ReconstructionWorldModelLoss: give symlog_target (ours) or reco_symlog (TorchRL's), not both."
            )
        if reco_loss not in ("l1", "l2"):
            raise ValueError(f"ReconstructionWorldModelLoss: reco_loss must be 'l1' or 'l2', got {reco_loss!r}.")
        if not isinstance(global_average, bool):
            raise TypeError(f"global_average must be a bool, got {global_average!r}.")
        register_coefficients(self, lambda_reconstruction=settings.lambda_reconstruction)
        self.symlog_target = bool(symlog_target)
        self.reco_symlog = reco_symlog
        self.reco_loss = reco_loss
        self.global_average = global_average

    def _reconstructed(self) -> list[tuple[NestedKey, NestedKey, bool | None]]:
        """``(observation key, prediction key, reco_symlog)`` of each reconstructed observation."""
        observations = self._observation_keys()
        predictions = self.tensor_keys.reco_pixels
        predictions = list(predictions) if isinstance(predictions, list) else [predictions]
        symlogs = self.reco_symlog if isinstance(self.reco_symlog, list) else [self.reco_symlog] * len(observations)
        if not observations or not len(observations) == len(predictions) == len(symlogs):
            raise ValueError(
                "ReconstructionWorldModelLoss: pixels, reco_pixels and reco_symlog must describe the same "
                f"nonzero number of observations; got {len(observations)}, {len(predictions)} and {len(symlogs)}."
            )
        return list(zip(observations, predictions, symlogs))

    def _representation(self, output: TensorDictBase) -> dict[str, torch.Tensor]:
        terms = []
        for observation, prediction, symlog_both in self._reconstructed():
            # (B, T, *obs) each
            terms.append(
                reconstruction_loss(
                    get_entry(self, output, "reco_pixels", prediction),
                    get_entry(self, output, "pixels", observation),
                    symlog_target=self.symlog_target,
                    reco_symlog=symlog_both,
                    reco_loss=self.reco_loss,
                    global_average=self.global_average,
                )
            )
        reconstruction = terms[0]
        for term in terms[1:]:
            reconstruction = reconstruction + term
        return {"loss_model_reco": self.lambda_reconstruction * reconstruction}
