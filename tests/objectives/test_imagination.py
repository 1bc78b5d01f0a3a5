from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import MultiOneHot, OneHot
from torchrl.objectives import DreamerV3ActorLoss
from torchrl.objectives.utils import ValueEstimators

from torchrl_r2 import DreamerNets, R2DreamerConfig
from torchrl_r2.objectives.imagination import ImaginationActorLoss

H = 4


GAMMA = 0.99


def _losses(nets: DreamerNets, discount_first_step: bool = False):
    kwargs = dict(
        continuation_model=nets.continuation_model(),
        imagination_horizon=H,
        entropy_bonus=3e-4,
        use_reinforce=True,
    )
    ours = ImaginationActorLoss(
        nets.actor, nets.value_model(), nets.imagination_env(), discount_first_step=discount_first_step,
        **kwargs,
    )
    theirs = DreamerV3ActorLoss(nets.actor, nets.value_model(), nets.imagination_env(), **kwargs)
    for loss in (ours, theirs):
        loss.make_value_estimator(ValueEstimators.TDLambda, gamma=GAMMA, lmbda=0.95)
    return ours, theirs


@pytest.fixture(params=["continuous", "one_hot", "multi_one_hot"])
def nets(request):
    torch.manual_seed(0)
    actions = {
        "continuous": {"action_dim": 2},
        "one_hot": {"action_spec": OneHot(3)},
        "multi_one_hot": {"action_spec": MultiOneHot([2, 3])},
    }[request.param]
    nets = DreamerNets(R2DreamerConfig(size="tiny"), **actions)
    # Non-trivial but well-conditioned heads (the reward and critic start at zero): each
    # two-hot distribution is a narrow bump on a moderate bin (bin 127 is 0; the reward's
    # centre decodes to about 2, the critic's to about 7) plus a small state-dependent part,
    # so decoded values and returns are O(1-10), not the symexp millions of random logits,
    # and float32 sums in any order agree to the default tolerances.
    bins = torch.arange(255.0)
    with torch.no_grad():
        for head, centre in ((nets.reward, 134), (nets.value, 140)):
            head.model[-1].weight.normal_(0, 0.05)
            head.model[-1].bias.copy_(-0.5 * ((bins - centre) / 2) ** 2)
    return nets


def _start(nets, n=6):
    gen = torch.Generator().manual_seed(1)
    state = torch.nn.functional.one_hot(
        torch.randint(0, nets.config.model.classes, (n, nets.config.model.stoch), generator=gen),
        nets.config.model.classes,
    ).flatten(-2).float()
    return TensorDict({"state": state, "belief": torch.randn(n, nets.belief_dim, generator=gen)}, [n])


def _run_both(ours, theirs, start):
    torch.manual_seed(3)
    loss_ours, data_ours = ours(start.clone())
    torch.manual_seed(3)
    loss_theirs, data_theirs = theirs(start.clone())
    return loss_ours, data_ours, loss_theirs, data_theirs


class TestImaginationActorLoss:
    def test_matches_torchrl_actor_loss(self, nets):
        # TorchRL's weights (w_0 = c_0): the same maths, so the same losses for the same random stream.
        loss_ours, data_ours, loss_theirs, data_theirs = _run_both(*_losses(nets), _start(nets))
        # The fixture's heads keep the decoded values moderate (see ``nets``).
        assert 0.1 < data_ours["lambda_target"].abs().max() < 100
        for key in ("loss_actor", "actor_entropy", "return_scale", "return_high", "continuation_mean"):
            torch.testing.assert_close(loss_ours[key], loss_theirs[key], msg=key)
        for key in ["state", "belief", "action", "lambda_target", "discount_weight", ("next", "reward")]:
            torch.testing.assert_close(data_ours[key], data_theirs[key], msg=str(key))

    def test_first_step_weight_includes_gamma(self, nets):
        ours, theirs = _losses(nets, discount_first_step=True)
        loss_ours, data_ours, loss_theirs, data_theirs = _run_both(ours, theirs, _start(nets))
        # The same imagined trajectory; each weight is TorchRL's times gamma ...
        torch.testing.assert_close(data_ours["lambda_target"], data_theirs["lambda_target"])
        torch.testing.assert_close(data_ours["discount_weight"], GAMMA * data_theirs["discount_weight"])
        # ... which the equivalence test above would see (a 1 % change of the loss).
        assert not torch.allclose(loss_ours["loss_actor"], loss_theirs["loss_actor"], rtol=1e-3, atol=0)

    def test_weights_from_the_formula(self, nets):
        ours, _ = _losses(nets, discount_first_step=True)
        torch.manual_seed(3)
        _, imagined = ours(_start(nets))
        # (N, H): c_k, the continuation probability of imagined state k = 0 .. H-1
        continuation = imagined["continuation"].squeeze(-1).double()
        weight = imagined["discount_weight"].squeeze(-1).double()
        expected = torch.ones_like(weight)
        for k in range(H):  # w_k = prod_{j <= k} gamma * c_j
            for j in range(k + 1):
                expected[:, k] *= GAMMA * continuation[:, j]
        torch.testing.assert_close(weight, expected, rtol=1e-6, atol=0)
        torch.testing.assert_close(weight[:, 0], GAMMA * continuation[:, 0], rtol=1e-6, atol=0)
        assert not weight.requires_grad

    def test_discount_first_step_must_be_bool(self, nets):
        with pytest.raises(TypeError, match="discount_first_step must be a bool, got 1"):
            ImaginationActorLoss(
                nets.actor, nets.value_model(), nets.imagination_env(),
                continuation_model=nets.continuation_model(), discount_first_step=1,
            )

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
