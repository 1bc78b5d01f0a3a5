"""Decoder-free DreamerV3 world-model losses (R2-Dreamer, ``eq:world_loss``).

:class:`BarlowTwinsWorldModelLoss` is interface-compatible with
:class:`torchrl.objectives.DreamerV3ModelLoss`: it drops into
:class:`torchrl.objectives.DreamerV3Loss` and
:class:`torchrl.trainers.algorithms.DreamerV3OptimizationStepper` unchanged. Those
classes rely on four attributes of a model loss, all provided here:
``world_model`` (its ``in_keys``), ``tensor_keys.pixels``, ``tensor_keys.reward``
and ``detach_output``; and on ``forward(sample) -> (losses, posterior)``.

Shape letters: ``B`` batch, ``T`` time, ``S`` categoricals, ``K`` classes,
``E`` embedding, ``U`` reward bins.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey, unravel_key
from torchrl.modules import RSSMPriorV3, RSSMRolloutV3, SymExpTwoHot
from torchrl.objectives import LossModule, two_hot_cross_entropy

from torchrl_r2.objectives.functional import barlow_twins_terms, kl_terms
from torchrl_r2.objectives.weights import WorldModelWeights, register_coefficients
from torchrl_r2.validation import check_entries, check_number

__all__ = ["DecoderFreeWorldModelLoss", "BarlowTwinsWorldModelLoss", "rssm_input_entries"]

# Who is expected to write each ``("next", key)`` entry: used in error messages.
_WRITERS = {
    "pixels": "the replay sample (the environment's observation)",
    "reward": "the replay sample (the environment's reward)",
    "terminated": "the replay sample (the environment's terminated flag)",
    "encoded_latents": "the world model's image encoder",
    "projection": "the world model's projector (torchrl_r2.modules.Projector)",
    "reco_pixels": "the world model's decoder (torchrl_r2.modules.ReferenceImageDecoder)",
    "prior_logits": "the world model's RSSM prior (RSSMRolloutV3)",
    "posterior_logits": "the world model's RSSM posterior (RSSMRolloutV3)",
    "reward_logits": "the world model's reward head",
    "continue_pred": "the world model's continue head",
}


def rssm_input_entries(prior: TensorDictModuleBase) -> dict:
    """Expected ``state`` / ``belief`` / ``action`` entries of an ``RSSMPriorV3`` module, for checks.

    Returns ``{}`` for any other prior (nothing is known about its inputs).
    """
    module = getattr(prior, "module", None)
    if not isinstance(module, RSSMPriorV3) or len(prior.in_keys) != 3:
        return {}
    dtype = next(module.parameters()).dtype
    state, belief, action = map(unravel_key, prior.in_keys)
    return {
        state: ([(module.num_categoricals * module.num_classes,)], dtype),
        belief: ([(module.rnn_hidden_dim,)], dtype),
        action: ([tuple(module.action_shape)], dtype),
    }


class DecoderFreeWorldModelLoss(LossModule):
    """Shared terms of a decoder-free DreamerV3 world model (``eq:loss_components``).

    Runs ``world_model`` on ``[B, T]`` sequences and computes the prediction
    terms (255-bin symexp two-hot reward, Bernoulli continue) and the KL terms
    (dynamics and representation of the raw logits, free bits applied after
    summing over the categoricals: :func:`~torchrl_r2.objectives.functional.kl_terms`,
    which replaces TorchRL's ``categorical_kl_terms`` because that one takes
    ``log(softmax)`` and turns an underflowed probability into NaN without a mixture).
    Subclasses add the representation objective in :meth:`_representation`,
    which replaces DreamerV3's reconstruction. Use a subclass:
    :class:`BarlowTwinsWorldModelLoss` (R2-Dreamer), or the baselines
    :class:`~torchrl_r2.objectives.InfoNCEWorldModelLoss`,
    :class:`~torchrl_r2.objectives.DreamerProWorldModelLoss` and
    :class:`~torchrl_r2.objectives.ReconstructionWorldModelLoss` (Dreamer, which
    puts the decoder back: every baseline shares these terms, code and all).

    Args:
        world_model (TensorDictModuleBase): Maps a ``[B, T]`` sample to the
            entries named by :attr:`tensor_keys` under ``"next"``.
        weights (WorldModelWeights, optional): Reward, continue, dynamics and
            representation weights, free bits and the KL's unimix
            (:class:`~torchrl_r2.objectives.WorldModelWeights`). Defaults to
            ``WorldModelWeights()``: the paper's ``1.0, 1.0, 1.0, 0.1``, free bits
            ``1.0`` and the authors' KL of the raw logits (``unimix=0.0``).
        num_reward_bins (int, optional): Two-hot bins ``U``. Defaults to ``255``.
        detach_output (bool, optional): Detach the returned posterior. Keep
            ``False`` (the default, unlike TorchRL's) so that the replay value loss
            of :class:`torchrl.objectives.DreamerV3Loss` trains the representation,
            as in the paper.
        **weight_overrides (float): Fields of :class:`WorldModelWeights` by name
            (``lambda_reward=0.5``, ``free_bits=0.0``, ``unimix=0.01``, ...),
            applied over ``weights``; an unknown name raises ``TypeError``.

    The coefficients ``lambda_reward``, ``lambda_continue``, ``lambda_dynamic`` and
    ``lambda_representation`` (and each subclass's own) are buffers that follow
    ``.to()``; assigning a number (``loss.lambda_reward = 0.5``) updates them in
    place, so they can be scheduled (see :mod:`torchrl_r2.objectives.weights`).
    ``free_bits`` and ``unimix`` are plain floats: they choose code paths.

    Examples:
        >>> from torchrl_r2.objectives import BarlowTwinsWorldModelLoss, DecoderFreeWorldModelLoss
        >>> issubclass(BarlowTwinsWorldModelLoss, DecoderFreeWorldModelLoss)
        True
        >>> BarlowTwinsWorldModelLoss.representation_keys
        ('loss_model_barlow',)
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable tensordict keys; all are read under ``"next"``.

        Attributes:
            pixels (NestedKey): Observation (the sample's, used by the encoder).
                Defaults to ``"pixels"``.
            reward (NestedKey): True reward of the sample, ``[B, T, 1]``.
                Defaults to ``"reward"``.
            terminated (NestedKey): True terminal flag, ``[B, T, 1]`` bool; the
                continue target is ``1 - terminated``. Defaults to ``"terminated"``.
            encoded_latents (NestedKey): Image embedding ``e_t``, ``[B, T, E]``.
                Defaults to ``"encoded_latents"``.
            projection (NestedKey): Projector output ``k_t``, ``[B, T, E]``.
                Defaults to ``"projection"``.
            prior_logits (NestedKey): ``[B, T, S, K]``. Defaults to ``"prior_logits"``.
            posterior_logits (NestedKey): ``[B, T, S, K]``. Defaults to
                ``"posterior_logits"``.
            reward_logits (NestedKey): ``[B, T, U]``. Defaults to ``"reward_logits"``.
            continue_pred (NestedKey): Continue logit, ``[B, T, 1]``. Defaults to
                ``"continue_pred"``.
        """

        pixels: NestedKey = "pixels"
        reward: NestedKey = "reward"
        terminated: NestedKey = "terminated"
        encoded_latents: NestedKey = "encoded_latents"
        projection: NestedKey = "projection"
        prior_logits: NestedKey = "prior_logits"
        posterior_logits: NestedKey = "posterior_logits"
        reward_logits: NestedKey = "reward_logits"
        continue_pred: NestedKey = "continue_pred"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    #: Names of the loss entries added by the subclass, in output order.
    representation_keys: tuple[str, ...] = ()

    _schedulable_buffers = frozenset(WorldModelWeights.COEFFICIENTS)

    def __init__(
        self,
        world_model: TensorDictModuleBase,
        *,
        weights: WorldModelWeights | None = None,
        num_reward_bins: int = 255,
        detach_output: bool = False,
        **weight_overrides: float,
    ):
        super().__init__()
        weights = WorldModelWeights.merged(weights, weight_overrides, owner=type(self).__name__)
        check_number("num_reward_bins", num_reward_bins, integer=True, low=2)
        self.world_model = world_model
        coefficients = {name: getattr(weights, name) for name in WorldModelWeights.COEFFICIENTS}
        register_coefficients(self, **coefficients)
        self.free_bits = weights.free_bits
        self.unimix = weights.unimix
        self.detach_output = detach_output
        self.reward_two_hot = SymExpTwoHot(num_reward_bins)

    @property
    def in_keys(self) -> list[NestedKey]:
        """World-model inputs, RSSM reset keys and the true targets read under ``"next"``."""
        keys = self.tensor_keys
        return list(
            dict.fromkeys(
                [
                    *map(unravel_key, self.world_model.in_keys),
                    *self._resets(),
                    unravel_key(("next", keys.pixels)),
                    unravel_key(("next", keys.reward)),
                    unravel_key(("next", keys.terminated)),
                ]
            )
        )

    @property
    def out_keys(self) -> list[str]:
        return [
            *self.representation_keys,
            "loss_model_reward",
            "loss_model_continue",
            "loss_model_dynamic",
            "loss_model_representation",
        ]

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def _get(self, tensordict: TensorDictBase, name: str) -> torch.Tensor:
        key = getattr(self.tensor_keys, name)
        value = tensordict.get(("next", key), None)
        if value is None:
            raise KeyError(
                f"{type(self).__name__}: entry ('next', {key!r}) is missing; it should be "
                f"written by {_WRITERS[name]}. Present under 'next': "
                f"{sorted(map(str, tensordict.get('next', TensorDict()).keys(True, True)))}."
            )
        return value

    def _resets(self) -> list[NestedKey]:
        # RSSMRolloutV3 reads its reset key without declaring it in ``in_keys``.
        return [
            m.reset_key for m in self.world_model.modules()
            if isinstance(m, RSSMRolloutV3) and m.reset_key is not None
        ]

    def _check_inputs(self, sample: TensorDictBase, reward: torch.Tensor, terminated: torch.Tensor) -> None:
        """Keys, shapes and dtypes of the sample, before the world model runs."""
        owner = type(self).__name__
        batch = tuple(sample.batch_size)
        if len(batch) != 2:
            raise ValueError(f"{owner} expects a [B, T] sample; got batch_size {batch}.")
        check_entries(sample, {unravel_key(k): (None, None) for k in self.world_model.in_keys}, owner=owner)
        check_entries(sample, {key: ([(1,), ()], torch.bool) for key in self._resets()}, owner=owner)
        for rollout in self.world_model.modules():
            if isinstance(rollout, RSSMRolloutV3):
                check_entries(sample, rssm_input_entries(rollout.rssm_prior), owner=owner)
        for name, value in (("reward", reward), ("terminated", terminated)):
            if value.shape not in ((*batch, 1), batch):
                raise ValueError(f"{name} must be [B, T, 1] = {(*batch, 1)}; got {tuple(value.shape)}.")
        if terminated.dtype != torch.bool:
            raise TypeError(
                f"('next', {self.tensor_keys.terminated!r}) must be a bool tensor; got {terminated.dtype}."
            )
        if not reward.is_floating_point():
            raise TypeError(
                f"('next', {self.tensor_keys.reward!r}) must be floating point; got {reward.dtype}."
            )

    def _check_outputs(self, sample: TensorDictBase, terms: dict[str, torch.Tensor]) -> None:
        batch = tuple(sample.batch_size)
        prior, posterior = terms["prior_logits"], terms["posterior_logits"]
        if prior.shape != posterior.shape or prior.ndim != 4 or prior.shape[:2] != batch:
            raise ValueError(
                "prior_logits and posterior_logits must both be [B, T, S, K] with "
                f"B, T = {batch}; got {tuple(prior.shape)} and {tuple(posterior.shape)}."
            )
        bins = self.reward_two_hot.num_bins
        if terms["reward_logits"].shape != (*batch, bins):
            raise ValueError(
                f"reward_logits must be [B, T, {bins}] = {(*batch, bins)}; got "
                f"{tuple(terms['reward_logits'].shape)}."
            )
        if terms["continue_pred"].shape not in ((*batch, 1), batch):
            raise ValueError(
                f"continue_pred must be [B, T, 1] = {(*batch, 1)}; got {tuple(terms['continue_pred'].shape)}."
            )

    def _representation(self, output: TensorDictBase) -> dict[str, torch.Tensor]:
        """Return the representation loss entries (weighted) and diagnostics."""
        raise NotImplementedError

    def _projection_and_embedding(self, output: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        """The projector output ``k_t`` and the embedding ``e_t``, both ``[B, T, E]``."""
        # (B, T, E), (B, T, E)
        projection = self._get(output, "projection")
        embedding = self._get(output, "encoded_latents")
        if projection.shape != embedding.shape:
            raise ValueError(
                "projection and encoded_latents must have the same shape [B, T, E]; got "
                f"{tuple(projection.shape)} and {tuple(embedding.shape)}: the projector's "
                "output size must equal the encoder's embedding size."
            )
        return projection, embedding

    def forward(self, tensordict: TensorDictBase) -> tuple[TensorDictBase, TensorDictBase]:
        """Run the world model and compute every term of ``eq:world_loss``.

        Args:
            tensordict (TensorDictBase): ``[B, T]`` sample with the world model's
                inputs and the true ``("next", reward)`` / ``("next", terminated)``.
                It is not modified.

        Returns:
            ``(losses, posterior)``: scalar ``loss_model_*`` entries plus detached
            diagnostics, and the world-model output TensorDict (detached when
            ``detach_output``).
        """
        # Targets come from the caller's sample: the world model may write its own
        # predictions under the same names.
        reward = self._get(tensordict, "reward")
        terminated = self._get(tensordict, "terminated")
        self._get(tensordict, "pixels")
        self._check_inputs(tensordict, reward, terminated)
        # A shallow copy: the world model writes into it, not into the sample.
        output = self.world_model(tensordict.select(*tensordict.keys(True, True)))
        terms = {
            name: self._get(output, name)
            for name in ("prior_logits", "posterior_logits", "reward_logits", "continue_pred")
        }
        self._check_outputs(tensordict, terms)

        # (), () : KL summed over S, clipped at free bits per step, mean over B*T (in fp32)
        dynamic, representation = kl_terms(
            terms["posterior_logits"].float(),
            terms["prior_logits"].float(),
            free_bits=self.free_bits,
            unimix=self.unimix,
        )
        # (B, T) -> ()
        reward_nll = two_hot_cross_entropy(
            terms["reward_logits"].float(), reward.reshape(tensordict.batch_size), self.reward_two_hot.bins
        ).mean()
        # (B, T) -> ()
        continue_nll = F.binary_cross_entropy_with_logits(
            terms["continue_pred"].float().reshape(tensordict.batch_size),
            (~terminated).reshape(tensordict.batch_size).float(),
        )
        losses = TensorDict(
            {
                **self._representation(output),
                "loss_model_reward": self.lambda_reward * reward_nll,
                "loss_model_continue": self.lambda_continue * continue_nll,
                "loss_model_dynamic": self.lambda_dynamic * dynamic,
                "loss_model_representation": self.lambda_representation * representation,
                "kl_dynamic": dynamic.detach(),
                "kl_representation": representation.detach(),
            }
        )
        return losses, output.detach() if self.detach_output else output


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
        lambda_barlow (float, optional): ``beta_BT``. Defaults to ``0.05``.
        redundancy_weight (float, optional): ``alpha``. Defaults to ``5e-4``.
        eps (float, optional): Standardisation epsilon of Barlow Twins.
            Defaults to ``1e-5`` (paper; the authors' code uses ``1e-8``).
        **kwargs: ``weights``, ``num_reward_bins``, ``detach_output`` and the
            :class:`~torchrl_r2.objectives.WorldModelWeights` fields by name: see
            :class:`DecoderFreeWorldModelLoss`.

    Returns (from ``forward``): ``(losses, posterior)``. ``losses`` holds the
    scalars ``loss_model_barlow``, ``loss_model_reward``, ``loss_model_continue``,
    ``loss_model_dynamic``, ``loss_model_representation`` and the diagnostics
    ``barlow_invariance``, ``barlow_redundancy``, ``kl_dynamic``,
    ``kl_representation``; ``posterior`` is the world-model output.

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
        >>> posterior["next", "projection"].shape
        torch.Size([2, 4, 512])
    """

    representation_keys = ("loss_model_barlow",)
    _schedulable_buffers = frozenset({"lambda_barlow", "redundancy_weight"})

    def __init__(
        self,
        world_model: TensorDictModuleBase,
        *,
        lambda_barlow: float = 0.05,
        redundancy_weight: float = 5e-4,
        eps: float = 1e-5,
        **kwargs,
    ):
        super().__init__(world_model, **kwargs)
        check_number("lambda_barlow", lambda_barlow, low=0)
        check_number("redundancy_weight", redundancy_weight, low=0)
        check_number("eps", eps, low=0, strict=True)
        # Decided once: a loss built without the term never computes it (no projector needed).
        self._computes_barlow = lambda_barlow != 0
        register_coefficients(self, lambda_barlow=lambda_barlow, redundancy_weight=redundancy_weight)
        self.eps = eps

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
