from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import (
    InteractionType,
    ProbabilisticTensorDictModule,
    ProbabilisticTensorDictSequential,
    TensorDictModule,
    TensorDictSequential,
)
from torchrl.data import MultiOneHot, OneHot
from torchrl.modules import SafeSequential, WorldModelWrapper
from torchrl.objectives import DreamerV3ActorLoss
from torchrl.objectives.utils import ValueEstimators

from torchrl_r2 import DreamerNets, R2DreamerConfig
from torchrl_r2.cells import set_cell
from torchrl_r2.objectives.imagination import ImaginationActorLoss

H = 4


GAMMA = 0.99


def _wrapped_env(nets: DreamerNets, sequence=TensorDictSequential):
    """The imagination env with its prior's module in a one-module sequence, as TorchRL's script builds it."""
    env = nets.imagination_env()
    model = env.world_model
    env.world_model = WorldModelWrapper(sequence(model.get_transition_model_operator()), model.get_reward_operator())
    return env


def _losses(nets: DreamerNets, discount_first_step: bool = False, continuation: bool = True, env=None):
    kwargs = dict(
        continuation_model=nets.continuation_model() if continuation else None,
        imagination_horizon=H,
        entropy_bonus=3e-4,
        use_reinforce=True,
    )
    ours = ImaginationActorLoss(
        nets.actor,
        nets.value_model(),
        env or nets.imagination_env(),
        discount_first_step=discount_first_step,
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
    state = (
        torch.nn.functional.one_hot(
            torch.randint(0, nets.config.model.classes, (n, nets.config.model.stoch), generator=gen),
            nets.config.model.classes,
        )
        .flatten(-2)
        .float()
    )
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

    def test_matches_torchrl_without_a_continuation_model(self, nets):
        # TorchRL accepts no continuation model: every state continues, TD(lambda) returns.
        loss_ours, data_ours, loss_theirs, data_theirs = _run_both(*_losses(nets, continuation=False), _start(nets))
        for key in ("loss_actor", "actor_entropy", "return_scale", "continuation_mean"):
            torch.testing.assert_close(loss_ours[key], loss_theirs[key], msg=key)
        for key in ["lambda_target", "discount_weight", ("next", "reward")]:
            torch.testing.assert_close(data_ours[key], data_theirs[key], msg=str(key))
        for data in (data_ours, data_theirs):  # neither writes continuations it did not model
            assert "continuation" not in data.keys() and "continuation" not in data["next"].keys()

    @pytest.mark.parametrize("sequence", [TensorDictSequential, SafeSequential])
    def test_prior_in_a_sequence_as_torchrl_builds_it(self, nets, sequence):
        # TorchRL's script passes the prior as TensorDictSequential(TensorDictModule(prior, ...)).
        plain, theirs = _losses(nets)
        wrapped, _ = _losses(nets, env=_wrapped_env(nets, sequence))
        loss_plain, data_plain, loss_theirs, _ = _run_both(plain, theirs, _start(nets))
        torch.manual_seed(3)
        loss_wrapped, data_wrapped = wrapped(_start(nets))
        torch.testing.assert_close(loss_wrapped["loss_actor"], loss_plain["loss_actor"])
        torch.testing.assert_close(loss_wrapped["loss_actor"], loss_theirs["loss_actor"])
        torch.testing.assert_close(data_wrapped["next", "state"], data_plain["next", "state"])

    def test_transition_with_other_wiring_is_refused(self, nets):
        env = nets.imagination_env()
        transition = env.world_model.get_transition_model_operator()
        transition.out_keys = ["prior_logits", "belief", "state"]
        with pytest.raises(ValueError, match=r"writing \[_, 'state', 'belief'\]; got TensorDictModule"):
            _losses(nets, env=env)

    def test_set_keys_unknown_is_one_line(self, nets):
        ours, _ = _losses(nets)
        with pytest.raises(ValueError) as error:
            ours.set_keys(continuation_prob="c")
        assert "\n" not in str(error.value) and "Field(" not in str(error.value)
        assert str(error.value).endswith(
            "state, belief, reward, value, action, action_log_prob, done, terminated, continuation, discount_weight."
        )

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
                nets.actor,
                nets.value_model(),
                nets.imagination_env(),
                continuation_model=nets.continuation_model(),
                discount_first_step=1,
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

    def test_fake_data_has_torchrl_keys(self, nets):
        loss_ours, data_ours, _, data_theirs = _run_both(*_losses(nets), _start(nets))
        assert set(data_ours.keys(True, True)) == set(data_theirs.keys(True, True))
        for key, value in data_theirs.items(True, True):
            assert data_ours[key].shape == value.shape and data_ours[key].dtype == value.dtype, key
            assert not data_ours[key].requires_grad, key
        for key in ("done", "terminated", ("next", "done"), ("next", "terminated")):
            assert not data_ours[key].any()  # imagination does not end: the continuation carries it


def _pathwise(nets, **kwargs):
    ours = ImaginationActorLoss.with_torchrl_defaults(
        nets.actor,
        nets.value_model(),
        nets.imagination_env(),
        continuation_model=nets.continuation_model(),
        imagination_horizon=H,
        **kwargs,
    )
    theirs = DreamerV3ActorLoss(
        nets.actor,
        nets.value_model(),
        nets.imagination_env(),
        continuation_model=nets.continuation_model(),
        imagination_horizon=H,
        **kwargs,
    )
    for loss in (ours, theirs):
        loss.make_value_estimator(ValueEstimators.TDLambda, gamma=GAMMA, lmbda=0.95)
    return ours, theirs


def _actor_gradients(nets, losses):
    return torch.autograd.grad(losses["loss_actor"], list(nets.actor.parameters()))


class TestPathwiseGradient:
    """``use_reinforce=False``: TorchRL's default, the gradient of the returns through the imagined rollout."""

    def test_matches_torchrl_loss_data_and_gradients(self, nets):
        ours, theirs = _pathwise(nets)
        assert (ours.use_reinforce, ours.discount_first_step) == (False, False)
        loss_ours, data_ours, loss_theirs, data_theirs = _run_both(ours, theirs, _start(nets))
        for key in ("loss_actor", "actor_entropy", "return_scale", "continuation_mean"):
            torch.testing.assert_close(loss_ours[key], loss_theirs[key], msg=key)
        for key, value in data_theirs.items(True, True):
            torch.testing.assert_close(data_ours[key], value, msg=str(key))
        for mine, reference in zip(_actor_gradients(nets, loss_ours), _actor_gradients(nets, loss_theirs)):
            torch.testing.assert_close(mine, reference, rtol=1e-4, atol=1e-6)

    def test_gradient_reaches_the_actor_through_imagination(self, nets):
        # No entropy term: the actions reach the loss only through the prior's next states
        # (their rewards, values, continuations), so the actor's gradient comes through the dynamics.
        ours, _ = _pathwise(nets, entropy_bonus=0.0)
        losses, imagined = ours(_start(nets))
        assert sum(g.abs().sum() for g in _actor_gradients(nets, losses)) > 0
        assert not imagined["lambda_target"].requires_grad and not imagined["action"].requires_grad

    def test_only_the_actor_is_trained(self, nets):
        ours, _ = _pathwise(nets)
        losses, _ = ours(_start(nets))
        losses["loss_actor"].backward()
        assert all(p.grad is not None for p in nets.actor.parameters())
        for module in (nets.prior, nets.value, nets.reward, nets.cont):
            assert all(p.grad is None and p.requires_grad for p in module.parameters())  # held out, then restored

    def test_compiled_no_grad_cell_is_not_used(self, nets):
        ours, _ = _pathwise(nets)

        def no_grad_cell(state, belief):
            raise AssertionError("the pathwise gradient ran the no_grad cell")

        set_cell(ours, "imagine_step", no_grad_cell)
        losses, _ = ours(_start(nets))
        assert losses["loss_actor"].requires_grad

    def test_actions_without_a_gradient_raise(self, nets):
        # torch's OneHotCategorical has no rsample: its samples carry no gradient.
        actor = ProbabilisticTensorDictSequential(
            TensorDictModule(_Logits(nets), in_keys=["state", "belief"], out_keys=["logits"]),
            ProbabilisticTensorDictModule(
                in_keys=["logits"],
                out_keys=["action"],
                distribution_class=torch.distributions.OneHotCategorical,
                default_interaction_type=InteractionType.RANDOM,
            ),
        )
        loss = ImaginationActorLoss.with_torchrl_defaults(
            actor, nets.value_model(), nets.imagination_env(), imagination_horizon=H
        )
        with pytest.raises(ValueError, match=r"use_reinforce=False\) trains the actor through its sampled actions"):
            loss(_start(nets))
        with torch.no_grad():  # evaluation without gradients is fine
            loss(_start(nets))

    @pytest.mark.parametrize("flag", ["use_reinforce", "discount_first_step"])
    def test_flags_must_be_bools(self, nets, flag):
        with pytest.raises(TypeError, match=f"{flag} must be a bool, got 0"):
            ImaginationActorLoss(nets.actor, nets.value_model(), nets.imagination_env(), **{flag: 0})


class _Logits(torch.nn.Module):
    """Linear logits over the actions from ``(state, belief)``."""

    def __init__(self, nets: DreamerNets):
        super().__init__()
        self.linear = torch.nn.Linear(nets.state_dim + nets.belief_dim, nets.action_dim)

    def forward(self, state: torch.Tensor, belief: torch.Tensor) -> torch.Tensor:
        return self.linear(torch.cat([state, belief], -1))
