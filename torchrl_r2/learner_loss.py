"""The loss of one learner update, top to bottom: world model, imagination and actor, critic, replay critic.

:class:`R2DreamerLoss` is TorchRL's :class:`~torchrl.objectives.DreamerV3Loss` (same
keys, same constructor, a drop-in for TorchRL's stepper) with its ``forward`` written
out here, so that one update reads in two files: this one (what is computed) and
:mod:`torchrl_r2.stepper` (the backward pass, the guard, the optimiser and target
steps). Every ``loss_*`` term it returns has exactly one weight in the learner's
loss-weight table (:meth:`~torchrl_r2.R2DreamerConfig.loss_weight_table`), checked on
every call as dreamerv3 checks its ``loss_scales``: the world model's terms are weighted
inside the model loss (TorchRL's convention, so that the model losses stay drop-ins),
the actor's, the critic's and the replay critic's here.

Shape letters: ``B`` batch, ``T`` time, ``H`` imagination horizon.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.objectives import DreamerV3Loss, DreamerV3ValueLoss, LossModule

from torchrl_r2.objectives.imagination import ImaginationActorLoss
from torchrl_r2.settings import check_loss_weights

__all__ = ["R2DreamerLoss"]

#: The terms this module weighs; the model loss weighs the ``loss_model_*`` ones.
OWN_TERMS = ("loss_actor", "loss_value", "loss_replay_value")


def _weighted(weight: float, term: torch.Tensor) -> torch.Tensor:
    """``weight * term``, without a kernel for the default weight 1 (the product would be ``term`` exactly)."""
    return term if weight == 1.0 else weight * term


class R2DreamerLoss(DreamerV3Loss):
    """The learner's objective: the world model, the actor in imagination, the critic on imagined and replayed returns.

    Args:
        model_loss (LossModule): A world-model loss with TorchRL's ``DreamerV3ModelLoss``
            interface (its ``loss_model_*`` terms already weighted).
        actor_loss (ImaginationActorLoss): The actor's loss; it imagines from every posterior state.
        value_loss (DreamerV3ValueLoss): The critic's loss (TorchRL's).
        weights (Mapping[str, float]): The loss-weight table: every ``loss_*`` term of an
            update -> its weight; ``loss_actor``, ``loss_value`` and ``loss_replay_value``
            are applied here.
        continuation_horizon (float): The replay critic's ``1 / (1 - gamma)``.
        lmbda (float): The replay critic's lambda.

    Examples:
        >>> from torchrl_r2 import R2DreamerConfig, make_agent, make_sample
        >>> cfg = R2DreamerConfig(size="tiny", imagination_horizon=2)
        >>> agent = make_agent(cfg, action_dim=1)
        >>> losses = agent.loss_module(make_sample(cfg, action_dim=1, batch=2, length=3))
        >>> sorted(k for k in losses.keys() if k.startswith("loss_")) == sorted(cfg.loss_weight_table())
        True
    """

    def __init__(
        self,
        model_loss: LossModule,
        actor_loss: ImaginationActorLoss,
        value_loss: DreamerV3ValueLoss,
        *,
        weights: Mapping[str, float],
        continuation_horizon: float,
        lmbda: float,
    ):
        missing = [term for term in OWN_TERMS if term not in weights]
        if missing:
            raise ValueError(f"R2DreamerLoss: the loss-weight table has no row for {missing}; got {sorted(weights)}.")
        super().__init__(
            model_loss,
            actor_loss,
            value_loss,
            replay_value_loss_weight=weights["loss_replay_value"],
            continuation_horizon=continuation_horizon,
            lmbda=lmbda,
        )
        self.weights = dict(weights)

    def forward(self, sample: TensorDictBase) -> TensorDictBase:
        """The losses of one update on a ``[B, T]`` replay sample, and the detached posterior.

        Returns:
            Every ``loss_*`` term (weighted) and the diagnostics, scalars; under
            ``replay_context`` the detached posterior ``state`` and ``belief`` ``[B, T]``.
        """
        # 1. The world model on the replayed sequences: its loss_model_* terms and the posterior.
        model_losses, posterior = self.model_loss(sample)
        # 2. The actor: imagine H steps from every posterior state (detached), B*T starts.
        imagined_from = self._imagination_starts(posterior, sample.numel())
        actor_losses, imagined = self.actor_loss(imagined_from)
        # 3. The critic on the imagined lambda-returns.
        value_losses, _ = self.value_loss(imagined.detach())
        # 4. The critic on the replayed sequences, bootstrapped from the imagined returns.
        replay_value = self._replay_value(sample, posterior, imagined)
        weights = self.weights
        losses = model_losses.apply(torch.squeeze)
        losses.update(actor_losses).update(value_losses)
        losses.set("loss_actor", _weighted(weights["loss_actor"], losses.get("loss_actor")))
        losses.set("loss_value", _weighted(weights["loss_value"], losses.get("loss_value")))
        losses.set("loss_replay_value", _weighted(self.replay_value_loss_weight, replay_value))
        losses.set("replay_value", replay_value.detach())
        check_loss_weights(losses.keys(), weights, owner="R2DreamerLoss")
        keys = self.tensor_keys
        losses.set(keys.replay_context, posterior.get("next").select(keys.state, keys.belief).detach())
        return losses

    def _imagination_starts(self, posterior: TensorDictBase, count: int) -> TensorDictBase:
        """The ``[B*T]`` detached posterior states the actor imagines from."""
        state = posterior.get(("next", self.tensor_keys.state))
        belief = posterior.get(("next", self.tensor_keys.belief))
        keys = self.actor_loss.tensor_keys
        return TensorDict(
            {
                keys.state: state.detach().reshape(-1, state.shape[-1]),
                keys.belief: belief.detach().reshape(-1, belief.shape[-1]),
            },
            [count],
        )

    def _replay_value(self, sample: TensorDictBase, posterior: TensorDictBase, imagined: TensorDictBase):
        """The unweighted replay-critic loss (zero when its weight is zero: not computed)."""
        if not self.replay_value_loss_weight:
            return posterior.get(("next", self.tensor_keys.state)).new_zeros(())
        value_keys = self.value_loss.tensor_keys
        features = posterior.get("next").select(*self.value_loss.value_model.in_keys)
        # (B, T): the imagined lambda-return of each start, at its first step
        features.set(value_keys.bootstrap, imagined.get("lambda_target")[..., 0, 0].reshape(sample.batch_size))
        features.set("next", sample.get("next").select(value_keys.reward, value_keys.done, value_keys.terminated))
        replay = self.value_loss.replay_value_loss(features, horizon=self.continuation_horizon, lmbda=self.lmbda)
        return replay["loss_replay_value"]
