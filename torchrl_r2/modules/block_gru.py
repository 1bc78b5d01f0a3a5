"""TorchRL's DreamerV3 block GRU, stepped with fewer kernels and the same values.

Why: TorchRL 0.14.1's ``_DreamerV3BlockGRU.forward`` projects the action inside
every step, and its gated update flattens the three gates after ``unbind``, which
copies each of them (a kernel per gate per step, and one more each in the
backward pass). Here the action projection is a separate function, so a rollout
can project all ``T`` actions at once before its loop, and the gates are read as
views of the gate block ``[..., blocks, 3, size]``; the belief is flattened once,
at the end, and the gated sum ``u * c + (1 - u) * h`` is one ``torch.lerp(h, c, u)``
(one kernel for four). The formulas are TorchRL's; the values differ from TorchRL's
by float32 rounding: the interpolation rounds differently, and with the gates read
as views a few entries fall in the scalar tail of the vectorised CPU sigmoid and
tanh instead of the vector body (``tests/modules/test_rssm.py`` checks the beliefs
and logits to 1e-5).

The functions take TorchRL's module (``RSSMPriorV3(recurrent_model="block_gru").rnn``)
and use its parameters as they are; nothing here owns parameters.
"""

from __future__ import annotations

import torch
from torch import nn

from torchrl_r2._torchrl_compat import TORCHRL_BLOCK_LINEAR
from torchrl_r2.modules.scalars import scalar_like

__all__ = ["UPDATE_BIAS", "block_gru_action_features", "block_gru_update"]

#: The update gate's fixed logit offset (TorchRL's and DreamerV3's ``-1``).
UPDATE_BIAS = -1.0


def block_gru_action_features(rnn: nn.Module, action: torch.Tensor) -> torch.Tensor:
    """The block GRU's action projection ``[..., hidden]`` of ``action`` ``[..., A]``, any leading dims.

    The action is scaled by ``1 / max(1, |a|)`` first (``|a|`` detached), as in TorchRL's step.

    Args:
        rnn (nn.Module): TorchRL's block GRU (``RSSMPriorV3(..., recurrent_model="block_gru").rnn``).
        action (torch.Tensor): ``[..., A]``, e.g. ``[B, T, A]`` for all steps of a rollout.

    Returns:
        ``[..., hidden]`` features, the third input block of :func:`block_gru_update`.

    Examples:
        >>> import torch
        >>> from torchrl.modules import RSSMPriorV3
        >>> from torchrl_r2.modules.block_gru import block_gru_action_features
        >>> prior = RSSMPriorV3(action_shape=(2,), action_dim=2, hidden_dim=8, rnn_hidden_dim=8,
        ...                     num_categoricals=2, num_classes=4, recurrent_model="block_gru", num_blocks=2)
        >>> block_gru_action_features(prior.rnn, torch.randn(3, 5, 2)).shape
        torch.Size([3, 5, 8])
    """
    action = action / action.detach().abs().clamp_min(1)
    return rnn.action_projection(action)


def _block_linear(layer: nn.Module, value: torch.Tensor) -> torch.Tensor:
    """TorchRL's ``_DreamerV3BlockLinear`` on ``[..., blocks, in / blocks]``: ``[..., blocks, out / blocks]``.

    The same products and bias as its forward, without its flatten: the result is a view of
    the batched product's ``[blocks, N, out / blocks]`` output, so nothing is copied into
    ``[N, out]`` order (TorchRL's ``reshape`` of the transposed product copies, and so does its
    backward).
    """
    batch, blocks = value.shape[:-2], value.shape[-2]
    # (blocks, N, in / blocks) @ (blocks, in / blocks, out / blocks) -> (blocks, N, out / blocks)
    product = torch.bmm(value.reshape(-1, blocks, value.shape[-1]).transpose(0, 1), layer.weight.to(value.dtype))
    bias = layer.bias.to(product.dtype).view(blocks, -1)
    return product.transpose(0, 1).reshape(*batch, blocks, product.shape[-1]) + bias


def _hidden_layers(rnn: nn.Module, value: torch.Tensor) -> torch.Tensor:
    """``rnn.hidden_layers`` (TorchRL's [block linear, RMSNorm, SiLU] x L) on ``[..., blocks, F]``: ``[..., D]``."""
    layers = list(rnn.hidden_layers)
    if len(layers) % 3 or not all(isinstance(layer, TORCHRL_BLOCK_LINEAR) for layer in layers[::3]):
        return rnn.hidden_layers(value.flatten(-2))  # another layout: TorchRL's own modules
    for index in range(0, len(layers), 3):
        linear, norm, activation = layers[index : index + 3]
        if index:
            value = value.view(*value.shape[:-1], linear.num_blocks, -1)
        value = activation(norm(_block_linear(linear, value).flatten(-2)))
    return value


def block_gru_update(
    rnn: nn.Module, state: torch.Tensor, belief: torch.Tensor, action_features: torch.Tensor
) -> torch.Tensor:
    """One step of TorchRL's block GRU: the next belief ``[..., D]``, TorchRL's to float32 rounding.

    Args:
        rnn (nn.Module): TorchRL's block GRU.
        state (torch.Tensor): ``[..., S*K]`` stochastic state.
        belief (torch.Tensor): ``[..., D]`` deterministic state.
        action_features (torch.Tensor): ``[..., hidden]``, :func:`block_gru_action_features` of the action.

    Returns:
        ``[..., D]`` the updated belief.

    Examples:
        >>> import torch
        >>> from torchrl.modules import RSSMPriorV3
        >>> from torchrl_r2.modules.block_gru import block_gru_action_features, block_gru_update
        >>> prior = RSSMPriorV3(action_shape=(2,), action_dim=2, hidden_dim=8, rnn_hidden_dim=8,
        ...                     num_categoricals=2, num_classes=4, recurrent_model="block_gru", num_blocks=2)
        >>> state, belief, action = torch.zeros(3, 8), torch.randn(3, 8), torch.randn(3, 2)
        >>> ours = block_gru_update(prior.rnn, state, belief, block_gru_action_features(prior.rnn, action))
        >>> torch.allclose(ours, prior.rnn(state, belief, action), rtol=1e-5, atol=1e-6)
        True
    """
    features = torch.cat([rnn.belief_projection(belief), rnn.state_projection(state), action_features], -1)
    blocks = rnn.num_blocks
    batch = belief.shape[:-1]
    # (..., blocks, D / blocks) and (..., blocks, F): every block sees all the features
    grouped_belief = belief.reshape(*batch, blocks, belief.shape[-1] // blocks)
    repeated = features.unsqueeze(-2).expand(*batch, blocks, features.shape[-1])
    # (..., blocks, D / blocks + F), fed to the first block linear as it is (no flatten and split)
    hidden = _hidden_layers(rnn, torch.cat([grouped_belief, repeated], -1))
    # (..., blocks, 3, D / blocks) -> three (..., blocks, D / blocks) views: reset, candidate, update
    gates = _block_linear(rnn.gates, hidden.view(*batch, blocks, hidden.shape[-1] // blocks))
    reset, candidate, update = gates.unflatten(-1, (3, grouped_belief.shape[-1])).unbind(-2)
    reset = reset.sigmoid()
    candidate = (reset * candidate).tanh()
    update = (update + scalar_like(UPDATE_BIAS, update)).sigmoid()
    if not grouped_belief.dtype == candidate.dtype == update.dtype:
        # Mixed precision (bf16 gates, a float32 belief): TorchRL's sum, which promotes.
        return (update * candidate + (1 - update) * grouped_belief).flatten(-2)
    # update * candidate + (1 - update) * belief, as one interpolation kernel
    return torch.lerp(grouped_belief, candidate, update).flatten(-2)
