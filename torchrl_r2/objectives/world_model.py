"""R2-Dreamer's world-model loss (``eq:world_loss``) and its settings.

:class:`BarlowTwinsWorldModelLoss` is DreamerV3's world-model loss with the decoder
replaced by Barlow Twins; it is a drop-in for
:class:`torchrl.objectives.DreamerV3ModelLoss` (see
:mod:`torchrl_r2.objectives.decoder_free`, whose shared terms it adds to).
:class:`BarlowTwinsConfig` holds the settings of its term, with their defaults
written once, here: the loss takes them (``settings=``), and the ``"r2dreamer"``
method (:mod:`torchrl_r2.methods.r2dreamer`) makes them ``R2DreamerConfig.barlow_twins``
(Hydra ``model.barlow_twins.*``).

Shape letters: ``B`` batch, ``T`` time, ``E`` embedding.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from torchrl_r2.loss_settings import MethodSettings
from torchrl_r2.objectives.decoder_free import DecoderFreeWorldModelLoss
from torchrl_r2.objectives.functional import barlow_twins_terms
from torchrl_r2.objectives.weights import register_coefficients
from torchrl_r2.objectives.world_model_checks import rssm_input_entries

__all__ = ["BarlowTwinsConfig", "BarlowTwinsWorldModelLoss", "DecoderFreeWorldModelLoss", "rssm_input_entries"]


@dataclass
class BarlowTwinsConfig(MethodSettings):
    """Settings of R2-Dreamer's Barlow Twins term (``rep_loss="r2dreamer"``; Hydra ``model.barlow_twins.*``).

    Args:
        lambda_barlow (float): Barlow Twins weight ``beta_BT``. Defaults to ``0.05``.
        redundancy_weight (float): Barlow Twins ``alpha``. Defaults to ``5e-4``.
        eps (float): Standardisation epsilon. Defaults to ``1e-5`` (paper; the
            authors' code uses ``1e-8``).

    Examples:
        >>> from torchrl_r2.objectives import BarlowTwinsConfig
        >>> BarlowTwinsConfig(lambda_barlow=-1.0)
        Traceback (most recent call last):
        ...
        ValueError: BarlowTwinsConfig.lambda_barlow must be >= 0, got -1.0.
    """

    lambda_barlow: float = 0.05
    redundancy_weight: float = 5e-4
    eps: float = 1e-5

    _non_negative = ("lambda_barlow", "redundancy_weight")
    _positive = ("eps",)


class BarlowTwinsWorldModelLoss(DecoderFreeWorldModelLoss):
    """R2-Dreamer world-model loss: DreamerV3 without a decoder, plus Barlow Twins.

    Implements ``eq:world_loss`` (Eq. 4): ``lambda_barlow * L_BT`` +
    reward and continue NLL + ``beta_dyn * L_dyn`` + ``beta_rep * L_rep``. ``L_BT``
    (``eq:bt_loss``) correlates the projector output ``k_t`` with the **detached**
    image embedding ``e_t`` over all ``B*T`` steps, with no augmentation.
    ``lambda_barlow=0`` gives the paper's "Dreamer without decoder" ablation: the
    term is then not computed (its entry is zero) and the world model needs no
    projector. That is decided at construction: a schedule that raises the
    ``lambda_barlow`` buffer from zero later leaves the term out.

    Args:
        world_model (TensorDictModuleBase): Writes, under ``"next"``,
            ``encoded_latents`` ``[B, T, E]``, ``projection`` ``[B, T, E]``,
            ``prior_logits`` / ``posterior_logits`` ``[B, T, S, K]``,
            ``reward_logits`` ``[B, T, 255]`` and ``continue_pred`` ``[B, T, 1]``
            (:func:`torchrl_r2.make_world_model` builds one). Its ``in_keys`` are
            the sample keys it needs.
        settings (BarlowTwinsConfig, optional): The term's settings. Defaults to
            ``BarlowTwinsConfig()``: ``lambda_barlow`` 0.05, ``redundancy_weight``
            5e-4, ``eps`` 1e-5.
        lambda_barlow (float, optional): ``beta_BT``, over ``settings``.
        redundancy_weight (float, optional): ``alpha``, over ``settings``.
        eps (float, optional): Standardisation epsilon of Barlow Twins, over ``settings``.
        **kwargs: ``weights``, ``num_reward_bins``, ``detach_output``, the
            :class:`~torchrl_r2.objectives.WorldModelWeights` fields by name and
            every keyword argument of TorchRL's ``DreamerV3ModelLoss``: see
            :class:`DecoderFreeWorldModelLoss`.

    In place of TorchRL's ``DreamerV3ModelLoss`` (``docs/torchrl_script.md``): put a
    projector in the world model, after the RSSM rollout, reading ``("next",
    "state")`` and ``("next", "belief")`` and writing ``("next", "projection")``; and
    read ``loss_model_barlow`` where TorchRL's code reads ``loss_model_reco``.

    Returns (from ``forward``): ``(losses, posterior)``. ``losses`` holds the
    ``[1]`` entries ``loss_model_barlow``, ``loss_model_reward``, ``loss_model_continue``,
    ``loss_model_dynamic``, ``loss_model_representation`` (``loss_model_kl`` in their
    place with ``kl_mode="balanced"``) and the diagnostics ``barlow_invariance``,
    ``barlow_redundancy``, ``kl_dynamic``, ``kl_representation``; ``posterior`` is
    the world-model output.

    Examples:
        >>> import torch
        >>> from torchrl_r2 import R2DreamerConfig, make_world_model, make_sample
        >>> from torchrl_r2.objectives import BarlowTwinsWorldModelLoss
        >>> cfg = R2DreamerConfig(size="tiny")
        >>> world_model = make_world_model(cfg, action_dim=2)
        >>> loss = BarlowTwinsWorldModelLoss(world_model)
        >>> losses, posterior = loss(make_sample(cfg, action_dim=2, batch=2, length=4))
        >>> sorted(k for k in losses.keys() if k.startswith("loss_"))
        ['loss_model_barlow', 'loss_model_continue', 'loss_model_dynamic', 'loss_model_representation', 'loss_model_reward']
        >>> losses["loss_model_barlow"].shape, posterior["next", "projection"].shape
        (torch.Size([1]), torch.Size([2, 4, 512]))
    """

    representation_keys = ("loss_model_barlow",)
    _schedulable_buffers = frozenset({"lambda_barlow", "redundancy_weight"})

    def __init__(
        self,
        world_model: TensorDictModuleBase,
        *,
        settings: BarlowTwinsConfig | None = None,
        lambda_barlow: float | None = None,
        redundancy_weight: float | None = None,
        eps: float | None = None,
        **kwargs,
    ):
        super().__init__(world_model, **kwargs)
        settings = BarlowTwinsConfig.merged(
            settings, lambda_barlow=lambda_barlow, redundancy_weight=redundancy_weight, eps=eps,
            owner=type(self).__name__,
        )
        # Decided once: a loss built without the term never computes it (no projector needed).
        self._computes_barlow = settings.lambda_barlow != 0
        register_coefficients(
            self, lambda_barlow=settings.lambda_barlow, redundancy_weight=settings.redundancy_weight
        )
        self.eps = settings.eps

    def _representation(self, output: TensorDictBase) -> dict[str, torch.Tensor]:
        if not self._computes_barlow:
            zero = self._get(output, "posterior_logits").new_zeros((), dtype=torch.float32)
            return {"loss_model_barlow": zero, "barlow_invariance": zero, "barlow_redundancy": zero}
        projection, embedding = self._projection_and_embedding(output)
        invariance, redundancy = barlow_twins_terms(
            projection, embedding, eps=self.eps, detach_target=True
        )
        barlow = invariance + self.redundancy_weight * redundancy
        return {
            "loss_model_barlow": self.lambda_barlow * barlow,
            "barlow_invariance": invariance.detach(),
            "barlow_redundancy": redundancy.detach(),
        }
