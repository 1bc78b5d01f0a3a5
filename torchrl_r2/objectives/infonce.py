"""Dreamer-InfoNCE: the contrastive baseline of the R2-Dreamer paper.

The paper's "Dreamer-InfoNCE" keeps R2-Dreamer's decoder-free world model and its
projector ``k_t = W [z_t; h_t]`` and replaces the Barlow Twins term by InfoNCE
(van den Oord et al., 2018) between ``k_t`` and the detached image embedding
``e_t``, without augmentation (the authors' ``rep_loss=infonce`` in ``dreamer.py``).
:class:`InfoNCESettings` holds its one setting (``R2DreamerConfig(method="infonce").method``,
Hydra ``model/method=infonce`` and ``model.method.*``; the method's entry is
:mod:`torchrl_r2.methods.infonce`).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from torchrl_r2.objectives.decoder_free import DecoderFreeWorldModelLoss
from torchrl_r2.objectives.functional import info_nce_terms
from torchrl_r2.objectives.weights import register_coefficients
from torchrl_r2.settings import InfoNCESettings

__all__ = ["InfoNCEWorldModelLoss"]


class InfoNCEWorldModelLoss(DecoderFreeWorldModelLoss):
    """Decoder-free DreamerV3 world-model loss with InfoNCE as the representation term.

    ``lambda_infonce * L_NCE`` + reward and continue NLL + ``beta_dyn * L_dyn`` +
    ``beta_rep * L_rep``: ``eq:world_loss`` with the Barlow Twins term swapped for
    InfoNCE, as the paper's Dreamer-InfoNCE baseline. Over the ``N = B*T`` steps of
    a batch the logits are the raw dot products ``k_i . e_j`` (no normalisation,
    no temperature, as the authors' code); the positive of step ``i`` is its own
    embedding, all other steps of the batch are negatives. ``e_t`` is detached, so
    the term trains the projector, the RSSM and, through the posterior, the
    encoder. It uses the same world model as :class:`BarlowTwinsWorldModelLoss`
    (with a projector).

    Args:
        world_model (TensorDictModuleBase): Writes, under ``"next"``,
            ``encoded_latents`` ``[B, T, E]``, ``projection`` ``[B, T, E]``,
            ``prior_logits`` / ``posterior_logits`` ``[B, T, S, K]``,
            ``reward_logits`` ``[B, T, 255]`` and ``continue_pred`` ``[B, T, 1]``
            (:func:`torchrl_r2.make_world_model` with ``method="infonce"``).
        settings (InfoNCESettings, optional): The term's settings. Defaults to
            ``InfoNCESettings()``, where the default is written.
        lambda_infonce (float, optional): Weight of InfoNCE, over ``settings``.
        **kwargs: ``weights``, ``num_reward_bins``, ``detach_output`` and the
            :class:`~torchrl_r2.settings.WorldModelWeights` fields by name: see
            :class:`~torchrl_r2.objectives.DecoderFreeWorldModelLoss`.

    Returns (from ``forward``): ``(losses, posterior)``. ``losses`` holds the
    ``[1]`` entries ``loss_model_infonce``, ``loss_model_reward``, ``loss_model_continue``,
    ``loss_model_dynamic``, ``loss_model_representation`` and the diagnostics
    ``infonce_accuracy`` (fraction of steps whose largest logit is the positive),
    ``kl_dynamic`` and ``kl_representation``; ``posterior`` is the world-model output.

    Examples:
        >>> from torchrl_r2 import R2DreamerConfig, make_world_model, make_sample
        >>> from torchrl_r2.objectives import InfoNCEWorldModelLoss
        >>> cfg = R2DreamerConfig(size="tiny", method="infonce")
        >>> loss = InfoNCEWorldModelLoss(make_world_model(cfg, action_dim=2))
        >>> losses, posterior = loss(make_sample(cfg, action_dim=2, batch=2, length=4))
        >>> losses["loss_model_infonce"].shape, losses["infonce_accuracy"].requires_grad
        (torch.Size([1]), False)
    """

    representation_keys = ("loss_model_infonce",)

    _schedulable_buffers = frozenset({"lambda_infonce"})

    def __init__(
        self,
        world_model: TensorDictModuleBase,
        *,
        settings: InfoNCESettings | None = None,
        lambda_infonce: float | None = None,
        **kwargs,
    ):
        super().__init__(world_model, **kwargs)
        settings = InfoNCESettings.merged(settings, lambda_infonce=lambda_infonce, owner=type(self).__name__)
        register_coefficients(self, lambda_infonce=settings.lambda_infonce)

    def _representation(self, output: TensorDictBase) -> dict[str, torch.Tensor]:
        projection, embedding = self._projection_and_embedding(output)
        # (), (): over the B*T steps; the embedding is the detached target
        info_nce, accuracy = info_nce_terms(projection, embedding, detach_target=True)
        return {"loss_model_infonce": self.lambda_infonce * info_nce, "infonce_accuracy": accuracy}
