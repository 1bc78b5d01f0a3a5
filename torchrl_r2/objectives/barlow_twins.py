"""The Barlow Twins losses: R2-Dreamer's world-model loss, and the term alone between two TensorDict entries.

:class:`BarlowTwinsWorldModelLoss` is DreamerV3's world-model loss with the decoder
replaced by Barlow Twins; it is a drop-in for
:class:`torchrl.objectives.DreamerV3ModelLoss` (see
:mod:`torchrl_r2.objectives.decoder_free`, whose shared terms it adds to). Its
settings are :class:`~torchrl_r2.settings.BarlowTwinsSettings` (``settings=``, where
the defaults are written; ``model.method`` of the ``"r2dreamer"`` method,
:mod:`torchrl_r2.methods.r2dreamer`). :class:`BarlowTwinsLoss` is the term alone, for
any pair of embeddings.

Shape letters: ``B`` batch, ``T`` time, ``E`` embedding.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule

from torchrl_r2.objectives.decoder_free import DecoderFreeWorldModelLoss
from torchrl_r2.objectives.functional import barlow_twins_terms
from torchrl_r2.objectives.keys import AcceptedKeysMixin
from torchrl_r2.objectives.weights import register_coefficients
from torchrl_r2.settings import BarlowTwinsSettings
from torchrl_r2.validation import check_number

__all__ = ["BarlowTwinsLoss", "BarlowTwinsWorldModelLoss"]

_DEFAULTS = BarlowTwinsSettings()


class BarlowTwinsLoss(AcceptedKeysMixin, LossModule):
    """Barlow Twins redundancy reduction between two embeddings (``eq:bt_loss``).

    A thin :class:`~torchrl.objectives.LossModule` around
    :func:`~torchrl_r2.objectives.functional.barlow_twins_loss`, for any pair of
    ``[..., D]`` embeddings in a TensorDict (all batch dimensions are samples).
    It holds no network: compute the two views upstream.

    Args:
        redundancy_weight (float, optional): ``alpha``, weight of the
            off-diagonal term. Defaults to :class:`~torchrl_r2.settings.BarlowTwinsSettings`'.
        eps (float, optional): Added to the per-feature std. Defaults to
            :class:`~torchrl_r2.settings.BarlowTwinsSettings`'.
        detach_target (bool, optional): Stop the gradient into the target view.
            Defaults to ``True``.

    Keys read: ``projection`` and ``target`` (see :meth:`set_keys`), both
    ``[*batch, D]``.

    Returns (from ``forward``): a TensorDict with the scalar
    ``loss_barlow_twins`` and the detached diagnostics ``invariance``
    (``sum_i (1 - C_ii)^2``) and ``redundancy`` (``sum_{i!=j} C_ij^2``).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_r2.objectives import BarlowTwinsLoss
        >>> loss = BarlowTwinsLoss()
        >>> loss.set_keys(projection=("agent", "k"), target="e")
        >>> td = TensorDict({("agent", "k"): torch.randn(8, 4, 16), "e": torch.randn(8, 4, 16)}, [8, 4])
        >>> out = loss(td)
        >>> sorted(out.keys())
        ['invariance', 'loss_barlow_twins', 'redundancy']
        >>> out["loss_barlow_twins"].shape
        torch.Size([])
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable tensordict keys.

        Attributes:
            projection (NestedKey): The trained view (``k_t`` in R2-Dreamer).
                Defaults to ``"projection"``.
            target (NestedKey): The target view (``e_t``), detached by default.
                Defaults to ``"target"``.
        """

        projection: NestedKey = "projection"
        target: NestedKey = "target"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys

    def __init__(
        self,
        *,
        redundancy_weight: float = _DEFAULTS.redundancy_weight,
        eps: float = _DEFAULTS.eps,
        detach_target: bool = True,
    ):
        super().__init__()
        check_number("redundancy_weight", redundancy_weight, low=0)
        check_number("eps", eps, low=0, strict=True)
        self.register_buffer("redundancy_weight", torch.tensor(float(redundancy_weight)))
        self.eps = eps
        self.detach_target = detach_target

    @property
    def in_keys(self) -> list[NestedKey]:
        return [self.tensor_keys.projection, self.tensor_keys.target]

    @property
    def out_keys(self) -> list[NestedKey]:
        return ["loss_barlow_twins", "invariance", "redundancy"]

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Compute the loss from the two configured entries of ``tensordict``."""
        views = []
        for name in ("projection", "target"):
            key = getattr(self.tensor_keys, name)
            value = tensordict.get(key, None)
            if value is None:
                raise KeyError(
                    f"BarlowTwinsLoss: the {name} key {key!r} is missing from the input "
                    f"TensorDict (it has {sorted(map(str, tensordict.keys(True, True)))})."
                )
            if not isinstance(value, torch.Tensor):
                raise TypeError(
                    f"BarlowTwinsLoss: the {name} key {key!r} must hold a tensor [..., D]; got {type(value).__name__}."
                )
            views.append(value)
        invariance, redundancy = barlow_twins_terms(*views, eps=self.eps, detach_target=self.detach_target)
        loss = invariance + self.redundancy_weight * redundancy
        return TensorDict(
            loss_barlow_twins=loss,
            invariance=invariance.detach(),
            redundancy=redundancy.detach(),
        )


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
        settings (BarlowTwinsSettings, optional): The term's settings. Defaults to
            ``BarlowTwinsSettings()``, where the defaults are written.
        lambda_barlow (float, optional): ``beta_BT``, over ``settings``.
        redundancy_weight (float, optional): ``alpha``, over ``settings``.
        eps (float, optional): Standardisation epsilon of Barlow Twins, over ``settings``.
        **kwargs: ``weights``, ``num_reward_bins``, ``detach_output``, the
            :class:`~torchrl_r2.settings.WorldModelWeights` fields by name and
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
        >>> sorted(k for k in losses.keys() if k.startswith("loss_"))  # doctest: +NORMALIZE_WHITESPACE
        ['loss_model_barlow', 'loss_model_continue', 'loss_model_dynamic', 'loss_model_representation',
            'loss_model_reward']
        >>> losses["loss_model_barlow"].shape, posterior["next", "projection"].shape
        (torch.Size([1]), torch.Size([2, 4, 512]))
    """

    representation_keys = ("loss_model_barlow",)
    _schedulable_buffers = frozenset({"lambda_barlow", "redundancy_weight"})

    def __init__(
        self,
        world_model: TensorDictModuleBase,
        *,
        settings: BarlowTwinsSettings | None = None,
        lambda_barlow: float | None = None,
        redundancy_weight: float | None = None,
        eps: float | None = None,
        **kwargs,
    ):
        super().__init__(world_model, **kwargs)
        settings = BarlowTwinsSettings.merged(
            settings,
            lambda_barlow=lambda_barlow,
            redundancy_weight=redundancy_weight,
            eps=eps,
            owner=type(self).__name__,
        )
        # Decided once: a loss built without the term never computes it (no projector needed).
        self._computes_barlow = settings.lambda_barlow != 0
        register_coefficients(self, lambda_barlow=settings.lambda_barlow, redundancy_weight=settings.redundancy_weight)
        self.eps = settings.eps

    def _representation(self, output: TensorDictBase) -> dict[str, torch.Tensor]:
        if not self._computes_barlow:
            zero = self._get(output, "posterior_logits").new_zeros((), dtype=torch.float32)
            return {"loss_model_barlow": zero, "barlow_invariance": zero, "barlow_redundancy": zero}
        projection, embedding = self._projection_and_embedding(output)
        invariance, redundancy = barlow_twins_terms(projection, embedding, eps=self.eps, detach_target=True)
        barlow = invariance + self.redundancy_weight * redundancy
        return {
            "loss_model_barlow": self.lambda_barlow * barlow,
            "barlow_invariance": invariance.detach(),
            "barlow_redundancy": redundancy.detach(),
        }
