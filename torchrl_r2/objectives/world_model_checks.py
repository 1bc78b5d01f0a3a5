"""Checks of a world-model loss's sample and of its world model's output, before any term is computed.

Each error names the entry, what was expected and what came, and for a missing
entry who should have written it (:data:`WRITERS`).
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import unravel_key
from torchrl.modules import RSSMPriorV3, RSSMRolloutV3

from torchrl_r2.validation import check_entries

__all__ = [
    "WRITERS",
    "check_outputs",
    "check_sample",
    "get_entry",
    "rssm_input_entries",
    "rssm_resets",
    "world_model_in_keys",
]

#: Who is expected to write each ``("next", key)`` entry, by accepted-key name: used in error messages.
WRITERS = {
    "pixels": "the replay sample (the environment's observation)",
    "reward": "the replay sample (the environment's reward)",
    "terminated": "the replay sample (the environment's terminated flag)",
    "done": "the replay sample (the environment's done flag)",
    "true_reward": "the loss (the sample's reward, moved there before the world model runs)",
    "predicted_reward": "the world model's reward head (a decoded reward: reward_two_hot=False)",
    "encoded_latents": "the world model's image encoder",
    "projection": "the world model's projector (torchrl_r2.modules.Projector)",
    "reco_pixels": "the world model's decoder (torchrl_r2.modules.ReferenceImageDecoder)",
    "prior_logits": "the world model's RSSM prior (RSSMRolloutV3)",
    "posterior_logits": "the world model's RSSM posterior (RSSMRolloutV3)",
    "reward_logits": "the world model's reward head",
    "continue_pred": "the world model's continue head",
    "state": "the world model's RSSM posterior (RSSMRolloutV3)",
    "belief": "the world model's RSSM prior (RSSMRolloutV3)",
}


def get_entry(loss, tensordict: TensorDictBase, name: str, key=None) -> torch.Tensor:
    """``tensordict[("next", key)]``, ``key`` defaulting to ``loss.tensor_keys.<name>``; a clear ``KeyError``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_r2.objectives.world_model_checks import get_entry
        >>> from torchrl_r2.objectives import BarlowTwinsWorldModelLoss
        >>> loss = BarlowTwinsWorldModelLoss(torch.nn.Identity())
        >>> get_entry(loss, TensorDict({("next", "reward"): torch.zeros(2)}), "reward").shape
        torch.Size([2])
    """
    key = getattr(loss.tensor_keys, name) if key is None else key
    value = tensordict.get(("next", key), None)
    if value is None:
        raise KeyError(
            f"{type(loss).__name__}: entry ('next', {key!r}) is missing; it should be "
            f"written by {WRITERS[name]}. Present under 'next': "
            f"{sorted(map(str, tensordict.get('next', TensorDict()).keys(True, True)))}."
        )
    return value


def rssm_input_entries(prior: TensorDictModuleBase) -> dict:
    """Expected ``state`` / ``belief`` / ``action`` entries of an ``RSSMPriorV3`` module, for checks.

    Returns ``{}`` for any other prior (nothing is known about its inputs).

    Examples:
        >>> import torch
        >>> from torchrl_r2.objectives.world_model_checks import rssm_input_entries
        >>> rssm_input_entries(torch.nn.Identity())
        {}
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


def world_model_in_keys(world_model: torch.nn.Module) -> list:
    """The world model's ``in_keys``, unravelled; ``[]`` for a module without them (its inputs are not known).

    TorchRL's tests and docstrings use plain ``nn.Module`` world models that read the
    sample themselves; those are accepted, and their inputs are not checked.

    Examples:
        >>> import torch
        >>> from tensordict.nn import TensorDictModule
        >>> from torchrl_r2.objectives.world_model_checks import world_model_in_keys
        >>> world_model_in_keys(TensorDictModule(torch.nn.Identity(), in_keys=[("next", "x")], out_keys=["y"]))
        [('next', 'x')]
        >>> world_model_in_keys(torch.nn.Identity())
        []
    """
    return [unravel_key(key) for key in getattr(world_model, "in_keys", ())]


def rssm_resets(world_model: torch.nn.Module) -> list:
    """The reset keys of the world model's ``RSSMRolloutV3`` modules (read without being in ``in_keys``).

    Examples:
        >>> from torchrl_r2 import R2DreamerConfig, make_world_model
        >>> from torchrl_r2.objectives.world_model_checks import rssm_resets
        >>> rssm_resets(make_world_model(R2DreamerConfig(size="tiny"), action_dim=1))
        ['is_init']
    """
    return [m.reset_key for m in world_model.modules() if isinstance(m, RSSMRolloutV3) and m.reset_key is not None]


def check_sample(
    loss, inputs: TensorDictBase, reward: torch.Tensor, terminated: torch.Tensor | None, terminal_key
) -> None:
    """Keys, shapes and dtypes of the world model's ``[B, T]`` input, before it runs.

    Args:
        loss: The world-model loss (its ``world_model`` and ``tensor_keys``).
        inputs (TensorDictBase): The ``[B, T]`` sample as the world model reads it:
            with its reward moved to ``("next", true_reward)``, so that a world model
            reading that entry is checked where it reads it.
        reward (torch.Tensor): The sample's true reward, float ``[B, T, 1]`` or ``[B, T]``.
        terminated (torch.Tensor or None): Its terminal flag, bool, same shapes;
            ``None`` when the loss has no continue term (nothing to check).
        terminal_key (NestedKey): Where ``terminated`` was read (for the message).

    Examples:
        >>> import torch
        >>> from torchrl_r2 import R2DreamerConfig, make_sample, make_world_model
        >>> from torchrl_r2.objectives import BarlowTwinsWorldModelLoss
        >>> from torchrl_r2.objectives.world_model_checks import check_sample
        >>> cfg = R2DreamerConfig(size="tiny")
        >>> loss = BarlowTwinsWorldModelLoss(make_world_model(cfg, action_dim=1))
        >>> sample = make_sample(cfg, 1, batch=2, length=3)
        >>> check_sample(loss, sample, sample["next", "reward"], sample["next", "terminated"].float(), "terminated")
        Traceback (most recent call last):
        ...
        TypeError: ('next', 'terminated') must be a bool tensor; got torch.float32.
    """
    owner = type(loss).__name__
    batch = tuple(inputs.batch_size)
    if len(batch) != 2:
        raise ValueError(f"{owner} expects a [B, T] sample; got batch_size {batch}.")
    world_model = loss.world_model
    check_entries(inputs, {key: (None, None) for key in world_model_in_keys(world_model)}, owner=owner)
    check_entries(inputs, {key: ([(1,), ()], torch.bool) for key in rssm_resets(world_model)}, owner=owner)
    for rollout in world_model.modules():
        if isinstance(rollout, RSSMRolloutV3):
            check_entries(inputs, rssm_input_entries(rollout.rssm_prior), owner=owner)
    targets = {"reward": reward} if terminated is None else {"reward": reward, "terminated": terminated}
    for name, value in targets.items():
        if value.shape not in ((*batch, 1), batch):
            raise ValueError(f"{name} must be [B, T, 1] = {(*batch, 1)}; got {tuple(value.shape)}.")
    if terminated is not None and terminated.dtype != torch.bool:
        raise TypeError(f"('next', {terminal_key!r}) must be a bool tensor; got {terminated.dtype}.")
    if not reward.is_floating_point():
        raise TypeError(f"('next', {loss.tensor_keys.reward!r}) must be floating point; got {reward.dtype}.")


def check_outputs(batch: tuple[int, ...], terms: dict[str, torch.Tensor], bins: int | None) -> None:
    """Shapes of the world model's outputs: logits ``[B, T, S, K]``, reward, continue.

    Args:
        batch (tuple of int): ``(B, T)``.
        terms (dict): ``prior_logits``, ``posterior_logits``, ``reward`` (the reward
            logits ``[B, T, bins]``, or a decoded reward when ``bins`` is ``None``) and,
            when the loss has a continue term, ``continue_pred``.
        bins (int or None): The two-hot bins ``U``.

    Examples:
        >>> import torch
        >>> from torchrl_r2.objectives.world_model_checks import check_outputs
        >>> logits = torch.zeros(2, 3, 4, 4)
        >>> terms = {"prior_logits": logits, "posterior_logits": logits, "continue_pred": torch.zeros(2, 3, 1)}
        >>> check_outputs((2, 3), {**terms, "reward": torch.zeros(2, 3, 255)}, 255)
        >>> check_outputs((2, 3), {**terms, "reward": torch.zeros(2, 3, 2)}, None)
        Traceback (most recent call last):
        ...
        ValueError: reward must be [B, T, 1] = (2, 3, 1); got (2, 3, 2).
    """
    batch = tuple(batch)
    prior, posterior = terms["prior_logits"], terms["posterior_logits"]
    if prior.shape != posterior.shape or prior.ndim != 4 or prior.shape[:2] != batch:
        raise ValueError(
            "prior_logits and posterior_logits must both be [B, T, S, K] with "
            f"B, T = {batch}; got {tuple(prior.shape)} and {tuple(posterior.shape)}."
        )
    reward = terms["reward"]
    if bins is not None and reward.shape != (*batch, bins):
        raise ValueError(f"reward_logits must be [B, T, {bins}] = {(*batch, bins)}; got {tuple(reward.shape)}.")
    shapes = {name: terms[name] for name in ("continue_pred",) if name in terms}
    if bins is None:
        shapes["reward"] = reward
    for name, value in shapes.items():
        if value.shape not in ((*batch, 1), batch):
            raise ValueError(f"{name} must be [B, T, 1] = {(*batch, 1)}; got {tuple(value.shape)}.")
