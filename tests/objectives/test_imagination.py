from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.objectives import DreamerV3ActorLoss
from torchrl.objectives.utils import ValueEstimators

from torchrl_r2 import DreamerNets, R2DreamerConfig
from torchrl_r2.objectives.imagination import ImaginationActorLoss

H = 4


def _losses(nets: DreamerNets):
    kwargs = dict(
        continuation_model=nets.continuation_model(),
        imagination_horizon=H,
        entropy_bonus=3e-4,
        use_reinforce=True,
    )
    ours = ImaginationActorLoss(nets.actor, nets.value_model(), nets.imagination_env(), **kwargs)
    theirs = DreamerV3ActorLoss(nets.actor, nets.value_model(), nets.imagination_env(), **kwargs)
    for loss in (ours, theirs):
        loss.make_value_estimator(ValueEstimators.TDLambda, gamma=0.99, lmbda=0.95)
    return ours, theirs


@pytest.fixture
def nets():
    torch.manual_seed(0)
    nets = DreamerNets(R2DreamerConfig(size="tiny"), action_dim=2)
    with torch.no_grad():  # non-trivial heads (the reward and critic start at zero)
        for head in (nets.reward, nets.value):
            head.model[-1].weight.normal_(0, 0.1)
    return nets


def _start(nets, n=6):
    gen = torch.Generator().manual_seed(1)
    state = torch.nn.functional.one_hot(
        torch.randint(0, nets.config.model.classes, (n, nets.config.model.stoch), generator=gen),
        nets.config.model.classes,
    ).flatten(-2).float()
    return TensorDict({"state": state, "belief": torch.randn(n, nets.belief_dim, generator=gen)}, [n])


class TestImaginationActorLoss:
    def test_matches_torchrl_actor_loss(self, nets):
        ours, theirs = _losses(nets)
        start = _start(nets)
        torch.manual_seed(3)
        loss_ours, data_ours = ours(start.clone())
        torch.manual_seed(3)
        loss_theirs, data_theirs = theirs(start.clone())
        for key in ("loss_actor", "actor_entropy", "return_scale", "return_high", "continuation_mean"):
            torch.testing.assert_close(loss_ours[key], loss_theirs[key], msg=key)
        for key in ["state", "belief", "action", "lambda_target", "discount_weight", ("next", "reward")]:
            torch.testing.assert_close(data_ours[key], data_theirs[key], msg=str(key))

    def test_gradients_only_reach_the_actor(self, nets):
        ours, _ = _losses(nets)
        losses, imagined = ours(_start(nets))
        losses["loss_actor"].backward()
        assert all(p.grad is not None for p in nets.actor.parameters())
        for module in (nets.prior, nets.value, nets.reward, nets.cont):
            assert all(p.grad is None for p in module.parameters())
        assert not imagined["lambda_target"].requires_grad

    def test_shapes(self, nets):
        ours, _ = _losses(nets)
        _, imagined = ours(_start(nets, n=5))
        assert imagined.batch_size == (5, H)
        assert imagined["lambda_target"].shape == (5, H, 1)
        assert imagined["next", "state"].shape == (5, H, nets.state_dim)

    def test_reparameterised_estimator_rejected(self, nets):
        with pytest.raises(ValueError, match="use_reinforce=True only"):
            ImaginationActorLoss(
                nets.actor, nets.value_model(), nets.imagination_env(),
                continuation_model=nets.continuation_model(), use_reinforce=False,
            )

    def test_needs_continuation(self, nets):
        with pytest.raises(ValueError, match="continuation_model"):
            ImaginationActorLoss(nets.actor, nets.value_model(), nets.imagination_env())
