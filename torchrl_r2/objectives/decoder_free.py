"""The terms every world-model loss of the package shares: DreamerV3's, without the decoder.

:class:`DecoderFreeWorldModelLoss` runs the world model and computes the reward,
continue and KL terms of ``eq:loss_components``; each representation method's loss
subclasses it and adds its own term (:meth:`~DecoderFreeWorldModelLoss._representation`):
:class:`~torchrl_r2.objectives.BarlowTwinsWorldModelLoss` (R2-Dreamer), the
InfoNCE, DreamerPro and reconstruction baselines. Those subclasses are drop-ins for
:class:`torchrl.objectives.DreamerV3ModelLoss`: they accept every keyword argument
of TorchRL 0.14.1's class, with TorchRL's meaning when given (our defaults are the
authors'), take TorchRL's key names in :meth:`set_keys`, return ``[1]``-shaped
``loss_model_*`` entries as TorchRL does, and drop into
:class:`torchrl.objectives.DreamerV3Loss` and
:class:`torchrl.trainers.algorithms.DreamerV3OptimizationStepper` unchanged. Those
classes rely on four attributes of a model loss, all provided here:
``world_model`` (its ``in_keys``), ``tensor_keys.pixels``, ``tensor_keys.reward``
and ``detach_output``; and on ``forward(sample) -> (losses, posterior)``. The
shared terms are in :mod:`torchrl_r2.objectives.model_terms`.

Shape letters: ``B`` batch, ``T`` time, ``S`` categoricals, ``K`` classes,
``E`` embedding, ``U`` reward bins.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import ClassVar

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey, unravel_key
from torchrl.modules import SymExpTwoHot
from torchrl.objectives import LossModule

from torchrl_r2.objectives.keys import AcceptedKeysMixin
from torchrl_r2.objectives.model_terms import (
    KL_MODES,
    check_kl_mode,
    continue_nll,
    kl_by_mode,
    refuse_decoder_arguments,
    reward_nll,
    weighted_kl,
)
from torchrl_r2.objectives.weights import register_coefficients
from torchrl_r2.objectives.world_model_checks import (
    check_outputs,
    check_sample,
    get_entry,
    rssm_resets,
    world_model_in_keys,
)
from torchrl_r2.settings import WorldModelWeights
from torchrl_r2.validation import check_number

__all__ = ["DecoderFreeWorldModelLoss"]


class DecoderFreeWorldModelLoss(AcceptedKeysMixin, LossModule):
    """Shared terms of a decoder-free DreamerV3 world model (``eq:loss_components``).

    Runs ``world_model`` on ``[B, T]`` sequences and computes the prediction
    terms (255-bin symexp two-hot reward, Bernoulli continue) and the KL terms
    (dynamics and representation of the raw logits, free bits applied after
    summing over the categoricals: :func:`~torchrl_r2.objectives.functional.kl_terms`,
    which replaces TorchRL's ``categorical_kl_terms`` because that one takes
    ``log(softmax)`` and turns an underflowed probability into NaN without a mixture).
    Subclasses add the representation objective in :meth:`_representation`,
    which replaces DreamerV3's reconstruction:
    :class:`~torchrl_r2.objectives.BarlowTwinsWorldModelLoss` (R2-Dreamer), and the
    baselines :class:`~torchrl_r2.objectives.InfoNCEWorldModelLoss`,
    :class:`~torchrl_r2.objectives.DreamerProWorldModelLoss` and
    :class:`~torchrl_r2.objectives.ReconstructionWorldModelLoss` (Dreamer, which
    puts the decoder back: every baseline shares these terms, code and all). This
    class itself has no representation term: it is the paper's "Dreamer without
    decoder" (``model/method=none``).

    Every keyword argument of TorchRL 0.14.1's ``DreamerV3ModelLoss`` is accepted,
    with TorchRL's meaning when given; the defaults are the authors' (TorchRL's
    differ: ``lambda_continue=0``, ``kl_mode="balanced"``, ``detach_output=True``).
    :meth:`with_torchrl_defaults` builds the loss with TorchRL's. Unlike TorchRL's,
    every setting that a mode would ignore raises, and an entry that a computed
    term needs raises when it is missing (TorchRL leaves a continue term without its
    inputs out). A term at weight ``0`` when the loss is built is not computed and
    its inputs are not read: the continue term at ``lambda_continue=0`` (no
    ``continue_pred``, ``terminated`` or ``done`` needed), as in TorchRL. That is
    decided once: a schedule that raises the ``lambda_continue`` buffer from zero
    later leaves the term out.

    Args:
        world_model (TensorDictModuleBase or nn.Module): Maps a ``[B, T]`` sample to
            the entries named by :attr:`tensor_keys` under ``"next"``. Its ``in_keys``
            are checked in the sample (with the reward moved to ``true_reward``); a
            plain ``nn.Module`` without them, as TorchRL's tests use, is run unchecked.
        weights (WorldModelWeights, optional): Reward, continue, dynamics and
            representation weights, free bits and the KL's unimix
            (:class:`~torchrl_r2.settings.WorldModelWeights`). Defaults to
            ``WorldModelWeights()``: the paper's ``1.0, 1.0, 1.0, 0.1``, free bits
            ``1.0`` and the authors' KL of the raw logits (``kl_unimix=0.0``).
        num_reward_bins (int, optional): Two-hot bins ``U``. Defaults to ``255``.
        detach_output (bool, optional): Detach the returned posterior. Keep
            ``False`` (the default, unlike TorchRL's) so that the replay value loss
            of :class:`torchrl.objectives.DreamerV3Loss` trains the representation,
            as in the paper.
        lambda_kl (float, optional): Scales every KL entry (TorchRL's). Defaults to ``1.0``.
        kl_mode (str, optional): ``"separate"``: ``loss_model_dynamic`` and
            ``loss_model_representation`` (the paper's); ``"balanced"``: one
            ``loss_model_kl``, TorchRL's ``categorical_kl_balanced`` (free bits per
            categorical, no mixture). Defaults to ``"separate"``.
        kl_alpha (float, optional): The balance of ``kl_mode="balanced"`` (only
            there). Defaults to ``0.8`` in that mode.
        continue_target_scale (float, optional): The continue target of a
            non-terminal step, in ``(0, 1]``: TorchRL's script puts the discount
            there (``1 - 1/horizon``, with ``gamma=1`` in the actor's value
            estimator), so keep it when porting. Defaults to ``1.0``.
        reward_two_hot (bool, optional): Two-hot reward logits at ``reward_logits``;
            ``False``: a decoded reward at ``("next", reward)`` of the output, squared
            symlog error (TorchRL's). Defaults to ``True``.
        global_average (bool, optional): TorchRL's switch of the reconstruction's
            reduction; ``False`` (its default) changes nothing without a decoder,
            ``True`` raises. Defaults to ``False``.
        continue_entry_when_off (bool, optional): With the continue term off
            (``lambda_continue=0``), still return ``loss_model_continue``, as zero, so
            that the entries do not depend on the weights; ``False`` leaves it out,
            as TorchRL does. Defaults to ``True``.
        lambda_reco, reco_loss, reco_symlog: TorchRL's reconstruction settings:
            a decoder-free loss has no reconstruction and raises ``ValueError``
            saying so (:class:`~torchrl_r2.objectives.ReconstructionWorldModelLoss`
            takes them). Default to ``None``.
        **weight_overrides (float): Fields of :class:`WorldModelWeights` by name
            (``lambda_reward=0.5``, ``free_bits=0.0``, ``kl_unimix=0.01``, ...; the
            KL's mixture also under TorchRL's name ``unimix``), applied over
            ``weights``; an unknown name raises ``TypeError``.

    The coefficients ``lambda_kl``, ``lambda_reward``, ``lambda_continue``,
    ``lambda_dynamic`` and ``lambda_representation`` (and each subclass's own) are
    buffers that follow ``.to()``; assigning a number (``loss.lambda_reward = 0.5``)
    updates them in place, so they can be scheduled (see
    :mod:`torchrl_r2.objectives.weights`). ``free_bits`` and ``unimix`` (the KL's
    mixture, TorchRL's attribute name) are plain floats: they choose code paths.

    Examples:
        >>> from torchrl_r2.objectives import BarlowTwinsWorldModelLoss, DecoderFreeWorldModelLoss
        >>> issubclass(BarlowTwinsWorldModelLoss, DecoderFreeWorldModelLoss)
        True
        >>> BarlowTwinsWorldModelLoss.representation_keys
        ('loss_model_barlow',)
        >>> loss = BarlowTwinsWorldModelLoss.with_torchrl_defaults(None)
        >>> loss.kl_mode, float(loss.lambda_continue), loss.detach_output, loss.out_keys
        ('balanced', 0.0, True, ['loss_model_barlow', 'loss_model_reward', 'loss_model_kl'])
        >>> BarlowTwinsWorldModelLoss(None, reco_loss="l1")  # doctest: +NORMALIZE_WHITESPACE
        Traceback (most recent call last):
        ...
        ValueError: BarlowTwinsWorldModelLoss: reco_loss='l1' configures the reconstruction term of TorchRL's
            DreamerV3ModelLoss, and this loss has no decoder (its representation term is loss_model_barlow): drop it, or
            use ReconstructionWorldModelLoss.
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable tensordict keys; all are read under ``"next"``.

        The names of TorchRL's ``DreamerV3ModelLoss`` for the same entries.

        Attributes:
            pixels (NestedKey or list of NestedKey): Observation (the sample's, used
                by the encoder). Defaults to ``"pixels"``.
            reward (NestedKey): True reward of the sample, ``[B, T, 1]``, and (with
                ``reward_two_hot=False``) the world model's decoded prediction.
                Defaults to ``"reward"``.
            true_reward (NestedKey): Where the output keeps the sample's reward: it
                moves there before the world model runs, as in TorchRL. Defaults to
                ``"true_reward"``.
            terminated (NestedKey): True terminal flag, ``[B, T, 1]`` bool; the
                continue target is ``1 - terminated``. Defaults to ``"terminated"``.
            done (NestedKey): Read in place of ``terminated`` when that entry is
                missing (TorchRL's fallback). Defaults to ``"done"``.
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

        pixels: NestedKey | list[NestedKey] = "pixels"
        reward: NestedKey = "reward"
        true_reward: NestedKey = "true_reward"
        terminated: NestedKey = "terminated"
        done: NestedKey = "done"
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
    _refused_keys = {
        "reco_pixels": "names the decoder's output, and this loss has no decoder "
        "(ReconstructionWorldModelLoss has one).",
    }

    _schedulable_buffers = frozenset({*WorldModelWeights.COEFFICIENTS, "lambda_kl"})

    #: TorchRL 0.14.1's ``DreamerV3ModelLoss`` defaults where ours (the authors') differ,
    #: and TorchRL's entries (no continue entry when the term is off).
    TORCHRL_DEFAULTS: ClassVar[dict] = {
        "lambda_continue": 0.0,
        "kl_mode": "balanced",
        "detach_output": True,
        "continue_entry_when_off": False,
    }

    def __init__(
        self,
        world_model: TensorDictModuleBase | torch.nn.Module,
        *,
        weights: WorldModelWeights | None = None,
        num_reward_bins: int = 255,
        detach_output: bool = False,
        lambda_kl: float = 1.0,
        kl_mode: str = "separate",
        kl_alpha: float | None = None,
        continue_target_scale: float = 1.0,
        reward_two_hot: bool = True,
        continue_entry_when_off: bool = True,
        global_average: bool = False,
        lambda_reco: float | None = None,
        reco_loss: str | None = None,
        reco_symlog: bool | list[bool] | None = None,
        **weight_overrides: float,
    ):
        super().__init__()
        owner = type(self).__name__
        refuse_decoder_arguments(
            self, lambda_reco=lambda_reco, reco_loss=reco_loss, reco_symlog=reco_symlog, global_average=global_average
        )
        weights = WorldModelWeights.merged(weights, weight_overrides, owner=owner)
        check_number("num_reward_bins", num_reward_bins, integer=True, low=2)
        check_number("lambda_kl", lambda_kl, low=0)
        check_number("continue_target_scale", continue_target_scale, low=0, strict=True, high=1, high_strict=False)
        for name, flag in (("reward_two_hot", reward_two_hot), ("continue_entry_when_off", continue_entry_when_off)):
            if not isinstance(flag, bool):
                raise TypeError(f"{owner}: {name} must be a bool, got {flag!r}.")
        self.kl_alpha = check_kl_mode(owner, kl_mode, kl_alpha, weights)
        self.kl_mode = kl_mode
        self.world_model = world_model
        coefficients = {name: getattr(weights, name) for name in WorldModelWeights.COEFFICIENTS}
        register_coefficients(self, **coefficients, lambda_kl=lambda_kl)
        self.free_bits = weights.free_bits
        #: The KL's mixture (``weights.kl_unimix``), under TorchRL's attribute name.
        self.unimix = weights.kl_unimix
        self.continue_target_scale = float(continue_target_scale)
        #: ``reward_two_hot`` as given (TorchRL's name holds our two-hot module).
        self.two_hot_reward = reward_two_hot
        self.detach_output = detach_output
        self.reward_two_hot = SymExpTwoHot(num_reward_bins)
        # Decided once, as TorchRL's lambda_continue > 0: an off term reads nothing.
        self._computes_continue = weights.lambda_continue != 0
        self.continue_entry_when_off = continue_entry_when_off

    @classmethod
    def with_torchrl_defaults(cls, world_model, **kwargs):
        """This loss with TorchRL 0.14.1's ``DreamerV3ModelLoss`` defaults (:attr:`TORCHRL_DEFAULTS`).

        For a TorchRL script: pass what it passes to ``DreamerV3ModelLoss``, and the
        loss returns TorchRL's entries (no ``loss_model_continue`` at
        ``lambda_continue=0``, ``loss_model_kl`` of the balanced KL) with TorchRL's
        values: ``lambda_continue=0``, ``kl_mode="balanced"``, ``detach_output=True``
        and, with a decoder, ``reco_symlog=True``. A decoder-free loss has
        its representation entry (``loss_model_barlow``, ...) in place of
        ``loss_model_reco``. Arguments given win over these defaults.

        Args:
            world_model (TensorDictModuleBase or nn.Module): As in the constructor.
            **kwargs: The constructor's keyword arguments.

        Examples:
            >>> from torchrl_r2.objectives import ReconstructionWorldModelLoss
            >>> loss = ReconstructionWorldModelLoss.with_torchrl_defaults(None, kl_mode="separate")
            >>> loss.kl_mode, loss.reco_symlog, loss.detach_output
            ('separate', True, True)
        """
        defaults = {name: value for name, value in cls.TORCHRL_DEFAULTS.items() if name not in kwargs}
        return cls(world_model, **defaults, **kwargs)

    def _observation_keys(self) -> list[NestedKey]:
        pixels = self.tensor_keys.pixels
        return list(pixels) if isinstance(pixels, list) else [pixels]

    @property
    def in_keys(self) -> list[NestedKey]:
        """World-model inputs (when it has ``in_keys``), RSSM reset keys and the true targets under ``"next"``."""
        keys = self.tensor_keys
        return list(
            dict.fromkeys(
                [
                    *world_model_in_keys(self.world_model),
                    *rssm_resets(self.world_model),
                    *(unravel_key(("next", key)) for key in self._observation_keys()),
                    unravel_key(("next", keys.reward)),
                    *(
                        (unravel_key(("next", keys.terminated)), unravel_key(("next", keys.done)))
                        if self._computes_continue
                        else ()
                    ),
                ]
            )
        )

    @property
    def out_keys(self) -> list[str]:
        continues = self._computes_continue or self.continue_entry_when_off
        return [
            *self.representation_keys,
            "loss_model_reward",
            *(["loss_model_continue"] if continues else []),
            *KL_MODES[self.kl_mode],
        ]

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def _get(self, tensordict: TensorDictBase, name: str) -> torch.Tensor:
        return get_entry(self, tensordict, name)

    def _terminated(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, NestedKey]:
        """``("next", terminated)``, or ``("next", done)`` when it is missing (TorchRL's fallback)."""
        keys = self.tensor_keys
        terminated = tensordict.get(("next", keys.terminated), None)
        if terminated is not None:
            return terminated, keys.terminated
        if tensordict.get(("next", keys.done), None) is None:
            raise KeyError(
                f"{type(self).__name__}: entries ('next', {keys.terminated!r}) and its fallback "
                f"('next', {keys.done!r}) are both missing; one should be written by the replay sample "
                "(the environment's terminated or done flag)."
            )
        return tensordict.get(("next", keys.done)), keys.done

    def _reward_prediction(self, output: TensorDictBase) -> torch.Tensor:
        """The reward head's output: the two-hot logits, or (``reward_two_hot=False``) the decoded reward.

        Logits missing at ``("next", reward_logits)`` are read at ``("next", reward)``
        with a ``DeprecationWarning``: TorchRL's deprecated layout, which it reads
        the same way until v0.16.
        """
        keys = self.tensor_keys
        if not self.two_hot_reward:
            return get_entry(self, output, "predicted_reward", keys.reward)
        logits = output.get(("next", keys.reward_logits), None)
        legacy = output.get(("next", keys.reward), None)
        if logits is not None or legacy is None:
            return self._get(output, "reward_logits")
        warnings.warn(
            f"{type(self).__name__}: reward logits at ('next', {keys.reward!r}), the decoded reward's key, are "
            f"TorchRL's deprecated layout (removed in v0.16); write them to ('next', {keys.reward_logits!r}).",
            DeprecationWarning,
            stacklevel=3,
        )
        return legacy

    def _continue_entry(self, terms: dict[str, torch.Tensor], terminated: torch.Tensor | None) -> dict:
        """``{"loss_model_continue": ...}``: the weighted NLL; zero or nothing when the term is off."""
        if self._computes_continue:
            term = continue_nll(terms["continue_pred"], terminated, self.continue_target_scale)
            return {"loss_model_continue": self.lambda_continue * term}
        if self.continue_entry_when_off:
            return {"loss_model_continue": terms["prior_logits"].new_zeros((), dtype=torch.float32)}
        return {}

    def _representation(self, output: TensorDictBase) -> dict[str, torch.Tensor]:
        """Return the representation loss entries (weighted) and diagnostics: none here."""
        return {}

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
                inputs, the true ``("next", reward)`` and, when the loss has a continue
                term, ``("next", terminated)`` (or ``("next", done)``). It is not modified.

        Returns:
            ``(losses, posterior)``: the ``loss_model_*`` entries plus detached
            diagnostics, each of shape ``[1]`` as in TorchRL; and the world-model
            output TensorDict (detached when ``detach_output``), which holds the
            sample's reward at ``("next", true_reward)``.
        """
        keys = self.tensor_keys
        # Targets come from the caller's sample: the world model may write its own
        # predictions under the same names.
        reward = self._get(tensordict, "reward")
        terminated, terminal_key = self._terminated(tensordict) if self._computes_continue else (None, None)
        for key in self._observation_keys():
            get_entry(self, tensordict, "pixels", key)
        # A shallow copy: the world model writes into it, not into the sample. The true
        # reward moves aside, as in TorchRL, so that a head may write its prediction there;
        # the world model's inputs are checked after the move, where it reads them.
        output = tensordict.select(*tensordict.keys(True, True))
        output.rename_key_(("next", keys.reward), ("next", keys.true_reward))
        check_sample(self, output, reward, terminated, terminal_key)
        output = self.world_model(output)
        terms = {name: self._get(output, name) for name in ("prior_logits", "posterior_logits")}
        terms["reward"] = self._reward_prediction(output)
        if self._computes_continue:
            terms["continue_pred"] = self._get(output, "continue_pred")
        bins = self.reward_two_hot.bins if self.two_hot_reward else None
        check_outputs(tensordict.batch_size, terms, None if bins is None else bins.numel())

        kl = kl_by_mode(
            self.kl_mode,
            terms["posterior_logits"],
            terms["prior_logits"],
            free_bits=self.free_bits,
            unimix=self.unimix,
            alpha=self.kl_alpha,
        )
        losses = TensorDict(
            {
                **self._representation(output),
                "loss_model_reward": self.lambda_reward * reward_nll(terms["reward"], reward, bins),
                **self._continue_entry(terms, terminated),
                **weighted_kl(self, kl),
            }
        )
        # [1] entries, as TorchRL's DreamerV3ModelLoss (DreamerV3Loss squeezes them).
        losses = losses.apply(lambda value: value.reshape(1))
        return losses, output.detach() if self.detach_output else output
