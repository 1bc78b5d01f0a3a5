"""The policy ``pi(I)`` whose saliency is measured: the acting policy's first step on a frame.

The acting policy of :meth:`~torchrl_r2.DreamerNets.acting_policy` is
recurrent (encoder, ``RSSMStateEstimatorV3``, actor). The paper computes saliency
on the first frame of an episode (section ``sec:analysis_latent``), where the
recurrent state is the reset one, so ``pi`` is a function of that frame alone.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from tensordict import TensorDict
from torch import nn
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_r2.nets import DreamerNets

__all__ = ["LATENTS", "FirstStepPolicy"]

#: Deterministic stand-ins for the sampled posterior latent (see :class:`FirstStepPolicy`).
LATENTS = ("probs", "mode")


class FirstStepPolicy(nn.Module):
    """``pi(I)``: the recurrent acting policy's mode action at the first step of an episode.

    The frames go through the encoder, then one RSSM step from the reset state
    (``state``, ``belief`` and ``previous_action`` zero, so ``belief =
    Deter(0, 0, 0)`` as in ``RSSMStateEstimatorV3`` at ``is_init``), the posterior
    and the actor, which returns ``tanh(mu)``. The acting policy samples the
    posterior latent; here it is replaced by a deterministic stand-in:

    - ``"probs"``: the posterior class probabilities with the 1% unimix, i.e. the
      expected one-hot latent. Smooth in the image, so small occlusions give
      graded scores.
    - ``"mode"``: the one-hot of the most likely class of each categorical (the
      reference's mode). Piecewise constant: a score is non-zero only where an
      occlusion flips a class.

    Args:
        nets (DreamerNets): Trained networks of a pixel agent.
        latent (str, optional): One of :data:`LATENTS`. Defaults to ``"probs"``.

    Shapes: input ``(N, C, H, W)`` float in ``[0, 1]`` (or uint8); output ``(N, A)``.

    Examples:
        >>> from torchrl_r2 import R2DreamerConfig
        >>> config = R2DreamerConfig(size="tiny")
        >>> nets = DreamerNets(config, action_dim=2, observation_shape=(3, 16, 16))
        >>> FirstStepPolicy(nets)(torch.rand(5, 3, 16, 16)).shape
        torch.Size([5, 2])
    """

    def __init__(self, nets: DreamerNets, latent: str = "probs"):
        super().__init__()
        if not nets.from_pixels:
            raise ValueError(
                "saliency needs a pixel agent; these networks read "
                f"{nets.observation_key!r} of shape {nets.observation_shape}."
            )
        if latent not in LATENTS:
            raise ValueError(f"latent={latent!r} is unknown; choose one of {LATENTS}.")
        self.nets = nets
        self.latent = latent

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        nets = self.nets
        count = frames.shape[0]
        # (N, E)
        embedding = nets.encoder(frames)
        # (1, S*K), (1, D), (1, A): the reset state
        reset = [embedding.new_zeros(1, size) for size in (nets.state_dim, nets.belief_dim, nets.action_dim)]
        # (1, D) -> (N, D): the first belief does not depend on the image
        belief = nets.prior(*reset)[2].expand(count, -1)
        # (N, S, K)
        logits, _ = nets.posterior(belief, embedding)
        if self.latent == "probs":
            unimix = nets.posterior.unimix
            latent = (1 - unimix) * logits.softmax(-1) + unimix / logits.shape[-1]
        else:
            latent = F.one_hot(logits.argmax(-1), logits.shape[-1]).to(logits.dtype)
        features = TensorDict({"state": latent.flatten(-2), "belief": belief}, batch_size=[count])
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            # (N, A) = tanh(mu)
            return nets.actor(features).get("action")
