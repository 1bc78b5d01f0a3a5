"""DreamerPro: the prototype-based baseline of the R2-Dreamer paper, on DreamerV3.

DreamerPro (Deng et al., 2022) drops the decoder and learns the representation
from two randomly shifted views of each sequence: a SwAV loss between the views'
prototype assignments and a temporal loss in which the latent state predicts the
assignment of its own frame, with targets from an EMA copy of the encoder. This
follows the authors' re-implementation in the R2-Dreamer code
(``rep_loss=dreamerpro`` in its ``dreamer.py``, settings ``model.dreamer_pro``).

The per-update state changes of DreamerPro (EMA of the target encoder and
projection, prototype re-normalisation, the update count that ends the prototype
freeze) run after the optimiser step in :class:`DreamerProUpdater`, a
:class:`torchrl.objectives.SoftUpdate` like the slow critic's, so the stepper
needs no DreamerPro-specific code. The freeze itself is a ``torch.where`` on the
count inside the loss: no host sync. Its settings are
:class:`~torchrl_r2.settings.DreamerProSettings` (``model.method`` of the ``"dreamerpro"``
method, :mod:`torchrl_r2.methods.dreamerpro`), where their defaults are written.

Shape letters: ``B`` batch, ``T`` time, ``E`` embedding, ``F`` RSSM feature,
``L`` prototype space, ``P`` prototypes.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from tensordict.utils import NestedKey
from torch import nn
from torchrl.objectives import SoftUpdate

from torchrl_r2.modules.prototypes import PrototypeHeads
from torchrl_r2.objectives.decoder_free import DecoderFreeWorldModelLoss
from torchrl_r2.objectives.functional import prototype_cross_entropy, sinkhorn_knopp
from torchrl_r2.objectives.weights import register_coefficients
from torchrl_r2.settings import DreamerProSettings
from torchrl_r2.transforms.random_shift import RandomShift

__all__ = ["DreamerProUpdater", "DreamerProWorldModelLoss"]


class _ObservationBranch(nn.Module):
    """``pixels -> observation_projection(encoder(pixels))``: the branch the EMA target copies."""

    def __init__(self, encoder: nn.Module, projection: nn.Module):
        super().__init__()
        self.encoder = encoder
        self.projection = projection

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        # (*batch, C, H, W) -> (*batch, E) -> (*batch, L)
        return self.projection(self.encoder(pixels))


def _scores(x: torch.Tensor, prototypes: torch.Tensor) -> torch.Tensor:
    """Cosines ``[..., P]`` of ``x`` ``[..., L]`` with unit prototypes ``[P, L]``, in float32."""
    with torch.autocast(device_type=x.device.type, enabled=False):
        return F.normalize(x.float(), dim=-1) @ prototypes.float().T


def _check_parts(world_model: nn.Module, encoder: nn.Module, heads: nn.Module) -> None:
    """``heads`` is a :class:`PrototypeHeads` and ``encoder`` a module of ``world_model`` with parameters."""
    if not isinstance(heads, PrototypeHeads):
        raise TypeError(f"heads must be a PrototypeHeads, got {type(heads).__name__}.")
    world_params = {id(p) for p in world_model.parameters()}
    encoder_params = list(encoder.parameters())
    if not encoder_params or any(id(p) not in world_params for p in encoder_params):
        raise ValueError(
            "encoder must be the image encoder inside world_model (with parameters): the "
            "EMA target follows it, and the views run through the world model."
        )


class DreamerProWorldModelLoss(DecoderFreeWorldModelLoss):
    """DreamerPro world-model loss: SwAV prototypes, a temporal term and an EMA target encoder.

    The prediction and KL terms are those of :class:`DecoderFreeWorldModelLoss`
    on the **un-augmented** batch. The representation terms use a second pass:
    the batch is concatenated with itself (``2B`` sequences), each sequence is
    shifted by its own random offset of up to ``shift`` pixels (the same for all
    ``T`` frames, :class:`~torchrl_r2.transforms.RandomShift`), and the encoder and
    the posterior rollout run again on these views. With ``o`` the projected view
    embeddings, ``s`` the projected posterior features and ``t`` the EMA encoder and
    projection applied to the same views (all L2-normalised and scored against
    the normalised prototypes, the first ``warm_up`` steps left out):

    - ``swav = 1/2 CE(o_1, Q_2) + 1/2 CE(o_2, Q_1)``, where ``Q_v`` are the
      Sinkhorn-Knopp assignments of ``t`` in view ``v`` and ``CE`` is
      :func:`~torchrl_r2.objectives.functional.prototype_cross_entropy` at
      temperature ``temperature``;
    - ``temporal = CE(s, Q)``: the latent state predicts its frame's assignment;
    - ``norm = mean (|o| - 1)^2 + mean (|s| - 1)^2`` over all steps, on the
      projections before normalisation.

    The targets carry no gradient (EMA weights, Sinkhorn under ``no_grad``). The
    prototypes receive no gradient while ``update_count < freeze_prototypes_updates``.
    Build a :class:`DreamerProUpdater` on this loss and step it after every
    optimiser step: it moves the EMA target, re-normalises the prototypes and
    counts the update (``update_count`` is a buffer, so it is checkpointed).

    Args:
        world_model (TensorDictModuleBase): Writes, under ``"next"``,
            ``encoded_latents`` ``[B, T, E]``, ``state`` ``[B, T, S*K]``,
            ``belief`` ``[B, T, D]``, ``prior_logits`` / ``posterior_logits``
            ``[B, T, S, K]``, ``reward_logits`` ``[B, T, 255]`` and
            ``continue_pred`` ``[B, T, 1]``; the views run through the part of a
            ``TensorDictSequential`` that writes the first three.
        encoder (nn.Module): The world model's image encoder (``[..., C, H, W]``
            to ``[..., E]``); its EMA copy gives the targets.
        heads (PrototypeHeads): Prototypes and the two projections.
        settings (DreamerProSettings, optional): The loss's settings (its
            ``num_prototypes``, ``prototype_dim`` and ``target_encoder_tau`` belong
            to the heads and the updater). Defaults to ``DreamerProSettings()``.
        lambda_swav, lambda_temporal, lambda_norm (float, optional): The weights,
            over ``settings``.
        temperature (float, optional): Softmax temperature of the scores, over
            ``settings``.
        sinkhorn_eps (float, optional): Over ``settings``.
        sinkhorn_iterations (int, optional): Over ``settings``.
        freeze_prototypes_updates (int, optional): Updates without prototype
            gradient, over ``settings``.
        shift (int, optional): Maximum shift of the views in pixels, over ``settings``.
        warm_up (int, optional): First steps of each sequence left out of the
            SwAV and temporal terms, over ``settings``.
        **kwargs: ``weights``, ``num_reward_bins``, ``detach_output`` and the
            :class:`~torchrl_r2.settings.WorldModelWeights` fields by name: see
            :class:`~torchrl_r2.objectives.DecoderFreeWorldModelLoss`.

    Returns (from ``forward``): ``(losses, posterior)``: the ``[1]`` entries
    ``loss_model_swav``, ``loss_model_temporal``, ``loss_model_norm``,
    ``loss_model_reward``, ``loss_model_continue``, ``loss_model_dynamic``,
    ``loss_model_representation`` and the diagnostics ``prototypes_frozen``
    (1.0 or 0.0), ``kl_dynamic``, ``kl_representation``; ``posterior`` is the
    world-model output of the un-augmented batch.

    Examples:
        >>> from torchrl_r2 import DreamerNets, R2DreamerConfig, make_sample
        >>> from torchrl_r2.objectives import DreamerProUpdater, DreamerProWorldModelLoss
        >>> cfg = R2DreamerConfig(size="tiny", method="dreamerpro")
        >>> nets = DreamerNets(cfg, action_dim=2)
        >>> loss = DreamerProWorldModelLoss(nets.world_model(), nets.encoder, nets.prototype_heads)
        >>> updater = DreamerProUpdater(loss)  # step it after every optimiser step
        >>> losses, _ = loss(make_sample(cfg, action_dim=2, batch=2, length=4))
        >>> sorted(loss.representation_keys), losses["prototypes_frozen"].item()
        (['loss_model_norm', 'loss_model_swav', 'loss_model_temporal'], 1.0)
        >>> updater.step()
        >>> loss.update_count
        tensor(1)
    """

    @dataclass
    class _AcceptedKeys(DecoderFreeWorldModelLoss._AcceptedKeys):
        """Configurable tensordict keys; all are read under ``"next"``.

        Attributes:
            pixels, reward, true_reward, terminated, done, encoded_latents, projection,
            prior_logits, posterior_logits, reward_logits, continue_pred (NestedKey): see
                :class:`DecoderFreeWorldModelLoss` (``projection`` is unused here).
            state (NestedKey): Posterior stochastic state ``[B, T, S*K]``.
                Defaults to ``"state"``.
            belief (NestedKey): Posterior deterministic state ``[B, T, D]``.
                Defaults to ``"belief"``.
        """

        state: NestedKey = "state"
        belief: NestedKey = "belief"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    representation_keys = ("loss_model_swav", "loss_model_temporal", "loss_model_norm")
    _schedulable_buffers = frozenset({"lambda_swav", "lambda_temporal", "lambda_norm"})

    observation_encoder: _ObservationBranch
    observation_encoder_params: TensorDictParams
    target_observation_encoder_params: TensorDictParams

    def __init__(
        self,
        world_model: TensorDictModuleBase,
        encoder: nn.Module,
        heads: PrototypeHeads,
        *,
        settings: DreamerProSettings | None = None,
        lambda_swav: float | None = None,
        lambda_temporal: float | None = None,
        lambda_norm: float | None = None,
        temperature: float | None = None,
        sinkhorn_eps: float | None = None,
        sinkhorn_iterations: int | None = None,
        freeze_prototypes_updates: int | None = None,
        shift: int | None = None,
        warm_up: int | None = None,
        **kwargs,
    ):
        super().__init__(world_model, **kwargs)
        settings = DreamerProSettings.merged(
            settings,
            owner=type(self).__name__,
            lambda_swav=lambda_swav,
            lambda_temporal=lambda_temporal,
            lambda_norm=lambda_norm,
            temperature=temperature,
            sinkhorn_eps=sinkhorn_eps,
            sinkhorn_iterations=sinkhorn_iterations,
            freeze_prototypes_updates=freeze_prototypes_updates,
            shift=shift,
            warm_up=warm_up,
        )
        _check_parts(world_model, encoder, heads)
        self.heads = heads
        register_coefficients(
            self,
            lambda_swav=settings.lambda_swav,
            lambda_temporal=settings.lambda_temporal,
            lambda_norm=settings.lambda_norm,
        )
        self.temperature = settings.temperature
        self.sinkhorn_eps = settings.sinkhorn_eps
        self.sinkhorn_iterations = settings.sinkhorn_iterations
        self.freeze_prototypes_updates = settings.freeze_prototypes_updates
        self.shift = settings.shift
        self.warm_up = settings.warm_up
        self.register_buffer("update_count", torch.zeros((), dtype=torch.long))
        # Online weights shared with the world model and the heads; the EMA copy
        # lives in ``target_observation_encoder_params`` (buffers).
        self.convert_to_functional(
            _ObservationBranch(encoder, heads.observation_projection),
            "observation_encoder",
            create_target_params=True,
        )
        self._forward_value_estimator_keys()

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        # Rebuilt whenever set_keys changes the keys they read and write.
        keys = self.tensor_keys
        self.augmentation = RandomShift(self.shift, in_keys=[("next", keys.pixels)], same_across_time=True)
        model = self.world_model
        if isinstance(model, TensorDictSequential):
            model = model.select_subsequence(
                out_keys=[("next", keys.encoded_latents), ("next", keys.state), ("next", keys.belief)]
            )
        # Shares the world model's modules: kept out of the state dict.
        self.__dict__["_view_model"] = model

    def _representation(self, output: TensorDictBase) -> dict[str, torch.Tensor]:
        keys, heads = self.tensor_keys, self.heads
        length = output.batch_size[1]
        if length <= self.warm_up:
            raise ValueError(f"DreamerProWorldModelLoss needs T > warm_up = {self.warm_up} steps; got T = {length}.")
        pixels = output.get(("next", keys.pixels))
        if pixels.ndim != 5:
            raise ValueError(
                f"DreamerProWorldModelLoss augments images: ('next', {keys.pixels!r}) must be [B, T, C, H, W]; got "
                f"{list(pixels.shape)}. DreamerPro needs pixel observations."
            )
        observation, latent, target = self._projections(output)
        norm = (observation.float().norm(dim=-1) - 1).pow(2).mean() + (latent.float().norm(dim=-1) - 1).pow(2).mean()
        frozen = self.update_count < self.freeze_prototypes_updates
        # (P, L): torch.where keeps the freeze free of host syncs; no gradient while frozen
        prototypes = torch.where(frozen, heads.prototypes.detach(), heads.prototypes)
        swav, temporal = self._prototype_terms(observation, latent, target, F.normalize(prototypes, dim=-1))
        return {
            "loss_model_swav": self.lambda_swav * swav,
            "loss_model_temporal": self.lambda_temporal * temporal,
            "loss_model_norm": self.lambda_norm * norm,
            "prototypes_frozen": frozen.float(),
        }

    def _projections(self, output: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The two shifted views' projected embeddings, projected latent features and EMA targets, ``[2B, T, L]``."""
        keys, heads = self.tensor_keys, self.heads
        inputs = output.select(*self.in_keys, strict=False)
        # (2B, T): the batch twice, each sequence with its own shift (same for all T frames)
        views = self.augmentation(torch.cat([inputs, inputs], 0))
        # preserve_module_state=False: the EMA tensors go in as they are (buffers); otherwise
        # tensordict wraps them in Parameters that stay in the target params after the call.
        with (
            torch.no_grad(),
            self.target_observation_encoder_params.to_module(self.observation_encoder, preserve_module_state=False),
        ):
            # (2B, T, L)
            target = self.observation_encoder(views.get(("next", keys.pixels)))
        views = self._view_model(views)
        # (2B, T, E), (2B, T, F)
        embedding = self._get(views, "encoded_latents")
        feature = torch.cat([self._get(views, "state"), self._get(views, "belief")], -1)
        # (2B, T, L), (2B, T, L)
        return heads.observation_projection(embedding), heads.feature_projection(feature), target

    def _prototype_terms(
        self, observation: torch.Tensor, latent: torch.Tensor, target: torch.Tensor, prototypes: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The unweighted SwAV and temporal terms against the unit ``prototypes`` ``[P, L]``."""
        start = self.warm_up
        # (2B, T - warm_up, P) cosine scores
        observation_scores = _scores(observation[:, start:], prototypes)
        latent_scores = _scores(latent[:, start:], prototypes)
        target_scores = _scores(target[:, start:], prototypes)
        # (B, T - warm_up, P) assignments of each view, balanced over that view's steps
        targets = [
            sinkhorn_knopp(scores.flatten(0, 1), eps=self.sinkhorn_eps, iterations=self.sinkhorn_iterations).reshape(
                scores.shape
            )
            for scores in target_scores.chunk(2, 0)
        ]
        first, second = observation_scores.chunk(2, 0)
        swav = 0.5 * (
            prototype_cross_entropy(first, targets[1], temperature=self.temperature)
            + prototype_cross_entropy(second, targets[0], temperature=self.temperature)
        )
        temporal = prototype_cross_entropy(latent_scores, torch.cat(targets, 0), temperature=self.temperature)
        return swav, temporal


class DreamerProUpdater(SoftUpdate):
    """Per-update state of :class:`DreamerProWorldModelLoss`, run after each optimiser step.

    A :class:`torchrl.objectives.SoftUpdate` of the EMA target (encoder and
    observation projection): ``target <- (1 - tau) * target + tau * online``. Its
    :meth:`step` then re-normalises the prototypes to unit length and adds one to
    the loss's ``update_count``. All in place, with no host sync; the stepper runs
    it next to the slow critic's update (see
    :class:`~torchrl_r2.stepper.TargetUpdaters`). The first update uses the
    target copied at construction, which equals the online weights then.

    Args:
        loss_module (DreamerProWorldModelLoss): The loss whose state it updates.
        tau (float, optional): EMA fraction per update, in ``(0, 1]``. Defaults to
            ``DreamerProSettings.target_encoder_tau``.

    Examples:
        >>> from torchrl_r2 import DreamerNets, R2DreamerConfig
        >>> from torchrl_r2.objectives import DreamerProUpdater, DreamerProWorldModelLoss
        >>> nets = DreamerNets(R2DreamerConfig(size="tiny", method="dreamerpro"), action_dim=1)
        >>> loss = DreamerProWorldModelLoss(nets.world_model(), nets.encoder, nets.prototype_heads)
        >>> updater = DreamerProUpdater(loss)
        >>> updater.step()
        >>> updater.loss_module.update_count.item()
        1
    """

    def __init__(self, loss_module: DreamerProWorldModelLoss, *, tau: float = DreamerProSettings().target_encoder_tau):
        if not isinstance(loss_module, DreamerProWorldModelLoss):
            raise TypeError(f"DreamerProUpdater needs a DreamerProWorldModelLoss, got {type(loss_module).__name__}.")
        if not 0 < tau <= 1:
            raise ValueError(f"tau must be in (0, 1], got {tau}.")
        super().__init__(loss_module, tau=tau)

    def step(self) -> None:
        super().step()
        self.loss_module.heads.normalize_prototypes_()
        self.loss_module.update_count.add_(1)
