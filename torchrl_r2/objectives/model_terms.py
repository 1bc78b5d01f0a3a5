"""The terms every world-model loss shares with TorchRL's ``DreamerV3ModelLoss``, and its options.

The world-model losses of this package
(:class:`~torchrl_r2.objectives.DecoderFreeWorldModelLoss` and its subclasses) accept
every keyword argument of TorchRL 0.14.1's ``DreamerV3ModelLoss``. This module holds
what those arguments change in the shared terms, one function per term:

- the KL, by ``kl_mode``: ``"separate"`` (our default, the paper's dynamics and
  representation terms, :func:`~torchrl_r2.objectives.functional.kl_terms`) or
  ``"balanced"`` (TorchRL's default, its ``categorical_kl_balanced`` with ``kl_alpha``);
  both scaled by ``lambda_kl``;
- the reward NLL: the symexp two-hot cross-entropy, or with ``reward_two_hot=False``
  the squared symlog error of a scalar prediction;
- the continue NLL, whose target ``1 - terminated`` is scaled by
  ``continue_target_scale`` (TorchRL's script puts the discount there, ``1 - 1/horizon``).

:data:`DECODER_ARGUMENTS` lists the arguments that configure the reconstruction term,
which a decoder-free loss refuses with the reason.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torchrl.objectives import categorical_kl_balanced, symlog, two_hot_cross_entropy

from torchrl_r2.objectives.functional import kl_terms
from torchrl_r2.settings import WorldModelWeights
from torchrl_r2.validation import check_number

__all__ = [
    "DECODER_ARGUMENTS",
    "KL_MODES",
    "check_kl_mode",
    "continue_nll",
    "kl_by_mode",
    "refuse_decoder_arguments",
    "reward_nll",
    "weighted_kl",
]

#: ``DreamerV3ModelLoss`` arguments of its reconstruction term (only
#: :class:`~torchrl_r2.objectives.ReconstructionWorldModelLoss` has one).
DECODER_ARGUMENTS = ("lambda_reco", "reco_loss", "reco_symlog", "global_average")

#: ``kl_mode`` -> the loss entries its terms become (:func:`weighted_kl`).
KL_MODES = {
    "separate": ("loss_model_dynamic", "loss_model_representation"),
    "balanced": ("loss_model_kl",),
}


def refuse_decoder_arguments(loss, **settings) -> None:
    """Raise ``ValueError`` for a reconstruction setting given to a decoder-free ``loss``.

    ``global_average=False`` (TorchRL's default) is accepted: it changes nothing
    without a reconstruction term; every other value of :data:`DECODER_ARGUMENTS`
    except ``None`` raises, naming the setting and why.

    Args:
        loss: The decoder-free loss (its class name and ``representation_keys`` go
            into the message).
        **settings: ``lambda_reco``, ``reco_loss``, ``reco_symlog``, ``global_average``.

    Examples:
        >>> from torchrl_r2.objectives import BarlowTwinsWorldModelLoss
        >>> from torchrl_r2.objectives.model_terms import refuse_decoder_arguments
        >>> loss = BarlowTwinsWorldModelLoss(None)
        >>> refuse_decoder_arguments(loss, lambda_reco=None, reco_loss=None, reco_symlog=None, global_average=False)
    """
    settings["global_average"] = settings.get("global_average") or None
    for name in DECODER_ARGUMENTS:
        value = settings[name]
        if value is not None:
            raise ValueError(
                f"{type(loss).__name__}: {name}={value!r} configures the reconstruction term of TorchRL's "
                f"DreamerV3ModelLoss, and this loss has no decoder ({_representation_terms(loss)}): drop it, or "
                "use ReconstructionWorldModelLoss."
            )


def _representation_terms(loss) -> str:
    keys = ", ".join(loss.representation_keys)
    return f"its representation term is {keys}" if keys else "nor any other representation term"


def check_kl_mode(owner: str, kl_mode: str, kl_alpha: float | None, weights: WorldModelWeights) -> float | None:
    """Validate ``kl_mode`` with the settings it uses or ignores; return ``kl_alpha`` (``0.8`` if balanced).

    ``kl_alpha`` belongs to ``"balanced"``, and ``lambda_dynamic``,
    ``lambda_representation`` and ``kl_unimix`` (away from their defaults) to
    ``"separate"``: given to the other mode, they raise ``ValueError`` (TorchRL ignores them).

    Examples:
        >>> from torchrl_r2.settings import WorldModelWeights
        >>> from torchrl_r2.objectives.model_terms import check_kl_mode
        >>> check_kl_mode("MyLoss", "balanced", None, WorldModelWeights())
        0.8
    """
    if kl_mode not in KL_MODES:
        raise ValueError(f"{owner}: kl_mode must be one of {sorted(KL_MODES)}, got {kl_mode!r}.")
    if kl_mode == "separate":
        if kl_alpha is not None:
            raise ValueError(
                f"{owner}: kl_alpha weighs TorchRL's balanced KL; pass kl_mode='balanced' with it "
                "(this loss defaults to kl_mode='separate', the paper's dynamics and representation terms)."
            )
        return None
    defaults = WorldModelWeights()
    ignored = [
        f"{name}={getattr(weights, name)}"
        for name in ("lambda_dynamic", "lambda_representation", "kl_unimix")
        if getattr(weights, name) != getattr(defaults, name)
    ]
    if ignored:
        raise ValueError(
            f"{owner}: kl_mode='balanced' has one KL term, weighted by lambda_kl, without a mixture; "
            f"{', '.join(ignored)} would be ignored: drop them, or use kl_mode='separate'."
        )
    alpha = 0.8 if kl_alpha is None else kl_alpha
    check_number("kl_alpha", alpha, low=0, high=1, high_strict=False)
    return alpha


def kl_by_mode(
    mode: str,
    posterior_logits: torch.Tensor,
    prior_logits: torch.Tensor,
    *,
    free_bits: float,
    unimix: float = 0.0,
    alpha: float | None = None,
) -> dict[str, torch.Tensor]:
    """The unweighted KL terms of ``kl_mode``; :func:`weighted_kl` turns them into loss entries.

    Args:
        mode (str): ``"separate"`` or ``"balanced"`` (:data:`KL_MODES`).
        posterior_logits (torch.Tensor): ``[B, T, S, K]``.
        prior_logits (torch.Tensor): ``[B, T, S, K]``.
        free_bits (float): Per step summed over ``S`` (separate) or per categorical (balanced).
        unimix (float, optional): The categoricals' mixture (separate only). Defaults to ``0.0``.
        alpha (float, optional): The balance (balanced only).

    Returns:
        ``{"dynamic", "representation"}`` (separate) or ``{"kl"}`` (balanced), scalars.

    Examples:
        >>> import torch
        >>> from torchrl_r2.objectives.model_terms import kl_by_mode
        >>> logits = torch.zeros(2, 3, 4, 5)
        >>> kl_by_mode("balanced", logits, logits, free_bits=0.0, alpha=0.8)
        {'kl': tensor(0.)}
    """
    if mode == "balanced":
        # (): alpha * KL(sg(q) || p) + (1 - alpha) * KL(q || sg(p)), free bits per categorical, no mixture
        kl = categorical_kl_balanced(posterior_logits.float(), prior_logits.float(), alpha=alpha, free_bits=free_bits)
        return {"kl": kl}
    # (), (): KL summed over S, clipped at free bits per step, mean over B*T (in fp32)
    dynamic, representation = kl_terms(
        posterior_logits.float(), prior_logits.float(), free_bits=free_bits, unimix=unimix
    )
    return {"dynamic": dynamic, "representation": representation}


def weighted_kl(loss, terms: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Loss entries of :func:`kl_by_mode`'s terms, weighted by ``loss``'s coefficient buffers.

    ``loss_model_dynamic = lambda_kl * lambda_dynamic * dynamic`` and
    ``loss_model_representation = lambda_kl * lambda_representation * representation``
    with the detached ``kl_dynamic``, ``kl_representation``; or
    ``loss_model_kl = lambda_kl * kl``.

    Args:
        loss: The world-model loss (its ``lambda_kl``, ``lambda_dynamic``,
            ``lambda_representation`` buffers).
        terms (dict): :func:`kl_by_mode`'s output.

    Examples:
        >>> import torch
        >>> from types import SimpleNamespace
        >>> from torchrl_r2.objectives.model_terms import weighted_kl
        >>> loss = SimpleNamespace(lambda_kl=2.0, lambda_dynamic=1.0, lambda_representation=0.1)
        >>> weighted_kl(loss, {"kl": torch.tensor(0.5)})
        {'loss_model_kl': tensor(1.)}
    """
    if "kl" in terms:
        return {"loss_model_kl": loss.lambda_kl * terms["kl"]}
    return {
        "loss_model_dynamic": loss.lambda_kl * loss.lambda_dynamic * terms["dynamic"],
        "loss_model_representation": loss.lambda_kl * loss.lambda_representation * terms["representation"],
        "kl_dynamic": terms["dynamic"].detach(),
        "kl_representation": terms["representation"].detach(),
    }


def reward_nll(prediction: torch.Tensor, reward: torch.Tensor, bins: torch.Tensor | None) -> torch.Tensor:
    """The reward term: two-hot cross-entropy over ``bins``, or (``bins=None``) a squared symlog error.

    Args:
        prediction (torch.Tensor): ``[B, T, U]`` logits, or ``[B, T, 1]`` / ``[B, T]``
            decoded rewards when ``bins`` is ``None`` (TorchRL's ``reward_two_hot=False``).
        reward (torch.Tensor): The true reward, ``[B, T, 1]`` or ``[B, T]``.
        bins (torch.Tensor or None): ``[U]`` symexp bins.

    Returns:
        The mean over ``B*T``, a scalar, in at least float32.

    Examples:
        >>> import torch
        >>> from torchrl_r2.objectives.model_terms import reward_nll
        >>> float(reward_nll(torch.full((1, 2, 1), 3.0), torch.full((1, 2, 1), 3.0), None))
        0.0
    """
    batch = prediction.shape[:2]
    if bins is not None:
        # (B, T) -> ()
        return two_hot_cross_entropy(prediction.float(), reward.reshape(batch), bins).mean()
    # (B, T) -> ()
    return (symlog(reward.float()) - symlog(prediction.float())).reshape(batch).pow(2).mean()


def continue_nll(logits: torch.Tensor, terminated: torch.Tensor, target_scale: float = 1.0) -> torch.Tensor:
    """Bernoulli NLL of the continue logit against ``target_scale * (1 - terminated)``.

    Args:
        logits (torch.Tensor): ``[B, T, 1]`` or ``[B, T]``.
        terminated (torch.Tensor): bool, ``[B, T, 1]`` or ``[B, T]``.
        target_scale (float, optional): TorchRL's ``continue_target_scale``: the
            target of a non-terminal step. Defaults to ``1.0``.

    Returns:
        The mean over ``B*T``, a scalar, in at least float32.

    Examples:
        >>> import torch
        >>> from torchrl_r2.objectives.model_terms import continue_nll
        >>> terminated = torch.zeros(1, 2, 1, dtype=torch.bool)
        >>> round(float(continue_nll(torch.zeros(1, 2, 1), terminated)), 4)  # log 2
        0.6931
    """
    batch = logits.shape[:2]
    target = (~terminated).reshape(batch).float()
    if target_scale != 1.0:
        target = target_scale * target
    # (B, T) -> ()
    return F.binary_cross_entropy_with_logits(logits.float().reshape(batch), target)
