from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import InteractionType, TensorDictModule, set_interaction_type
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs.model_based import DreamerEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP, RSSMPriorV3, WorldModelWrapper
from torchrl.objectives import DreamerV3ActorLoss
from torchrl.objectives.utils import ValueEstimators

from torchrl_r2.modules import DreamerV3ContinuousActor, DreamerV3OneHotActor
from torchrl_r2.modules.distributions import UnimixOneHotCategorical

#: The three ways to ask for the deterministic action.
DETERMINISTIC = [
    lambda: set_exploration_type(ExplorationType.DETERMINISTIC),
    lambda: set_interaction_type(InteractionType.DETERMINISTIC),
    lambda: set_exploration_type(ExplorationType.MODE),
]
DETERMINISTIC_IDS = ["exploration-deterministic", "interaction-deterministic", "mode"]


class TestDreamerV3ContinuousActor:
    state_dim = 4
    belief_dim = 8
    in_features = state_dim + belief_dim
    action_dim = 3
    num_cells = 16

    def make_actor(self, **kwargs) -> DreamerV3ContinuousActor:
        kwargs.setdefault("depth", 2)
        kwargs.setdefault("num_cells", self.num_cells)
        return DreamerV3ContinuousActor(self.in_features, self.action_dim, **kwargs)

    def make_data(self, *batch: int) -> TensorDict:
        return TensorDict(
            {
                "state": torch.randn(*batch, self.state_dim),
                "belief": torch.randn(*batch, self.belief_dim),
            },
            list(batch),
        )

    def set_head(self, actor: DreamerV3ContinuousActor, mu: torch.Tensor, raw_std: torch.Tensor) -> None:
        """Zero the output layer's weight so its output is exactly the bias ``[mu, raw_std]``."""
        weight, bias = list(actor.parameters())[-2:]
        assert weight.shape == (2 * self.action_dim, self.num_cells)
        assert bias.shape == (2 * self.action_dim,)
        with torch.no_grad():
            weight.zero_()
            bias.copy_(torch.cat([mu, raw_std]))

    def test_reference_parameter_count(self):
        actor = DreamerV3ContinuousActor(2560, 6, depth=3, num_cells=256)
        assert sum(p.numel() for p in actor.parameters()) == 791_052

    @pytest.mark.parametrize("batch", [(5,), (2, 3)])
    def test_keys_and_shapes(self, batch):
        torch.manual_seed(0)
        actor = self.make_actor(return_log_prob=True)
        out = actor(self.make_data(*batch))
        assert set(out.keys()) == {"state", "belief", "loc", "scale", "action", "action_log_prob"}
        for key in ("loc", "scale", "action"):
            assert out[key].shape == (*batch, self.action_dim)
        assert out["action_log_prob"].shape == batch
        assert actor.in_keys == ["state", "belief"]
        torch.testing.assert_close(out["action_log_prob"], actor.get_dist(out).log_prob(out["action"]))

    def test_no_log_prob_by_default(self):
        out = self.make_actor()(self.make_data(2))
        assert "action_log_prob" not in out.keys()

    def test_nested_keys(self):
        actor = self.make_actor(
            in_keys=[("latent", "state"), ("latent", "belief")],
            action_key=("agent", "action"),
            loc_key=("agent", "loc"),
            scale_key=("agent", "scale"),
        )
        data = TensorDict({"latent": self.make_data(2)}, [2])
        out = actor(data)
        assert out["agent", "action"].shape == (2, self.action_dim)
        assert out["agent", "loc"].shape == out["agent", "scale"].shape == (2, self.action_dim)

    def test_mean_and_std_bounds(self):
        torch.manual_seed(0)
        actor = self.make_actor(outscale=1.0)
        # Push the head to saturation in both directions.
        self.set_head(actor, torch.tensor([-50.0, 0.0, 50.0]), torch.tensor([-50.0, 0.0, 50.0]))
        out = actor(self.make_data(2, 3))
        assert (out["loc"].abs() <= 1).all()
        assert (out["scale"] >= 0.1).all() and (out["scale"] <= 1.0).all()
        torch.manual_seed(1)
        out = self.make_actor(outscale=1.0)(self.make_data(64) * 10)
        assert (out["loc"].abs() < 1).all()
        assert (out["scale"] > 0.1).all() and (out["scale"] < 1.0).all()

    def test_formula_log_prob_and_entropy(self):
        torch.manual_seed(0)
        actor = self.make_actor(min_std=0.2, max_std=1.5)
        mu = torch.tensor([0.3, -1.2, 2.0])
        raw_std = torch.tensor([-1.0, 0.5, -3.0])
        self.set_head(actor, mu, raw_std)
        # Independent computation from DreamerV3's bounded-normal formula.
        expected_loc = torch.tanh(mu)
        expected_scale = (1.5 - 0.2) * torch.sigmoid(raw_std + 2.0) + 0.2
        data = self.make_data(4)
        out = actor(data)
        torch.testing.assert_close(out["loc"], expected_loc.expand(4, -1))
        torch.testing.assert_close(out["scale"], expected_scale.expand(4, -1))

        action = torch.randn(4, self.action_dim) * 2
        reference = torch.distributions.Normal(expected_loc, expected_scale)
        hand_log_prob = (
            -((action - expected_loc) ** 2) / (2 * expected_scale**2)
            - expected_scale.log()
            - 0.5 * math.log(2 * math.pi)
        ).sum(-1)
        hand_entropy = (0.5 + 0.5 * math.log(2 * math.pi) + expected_scale.log()).sum(-1).expand(4)
        distribution = actor.get_dist(data)
        torch.testing.assert_close(distribution.log_prob(action), reference.log_prob(action).sum(-1))
        torch.testing.assert_close(distribution.log_prob(action), hand_log_prob)
        torch.testing.assert_close(distribution.entropy(), hand_entropy)

    @pytest.mark.parametrize("context", DETERMINISTIC, ids=DETERMINISTIC_IDS)
    def test_deterministic_action_is_tanh_mu(self, context):
        actor = self.make_actor()
        mu = torch.tensor([0.5, -2.0, 0.0])
        self.set_head(actor, mu, torch.zeros(self.action_dim))
        with context():
            first = actor(self.make_data(3))["action"]
            second = actor(self.make_data(3))["action"]
        torch.testing.assert_close(first, torch.tanh(mu).expand(3, -1))
        torch.testing.assert_close(second, first)

    def test_random_samples_vary_and_are_not_clipped(self):
        torch.manual_seed(0)
        actor = self.make_actor()
        # std ~ max_std = 1 and mean 0: about a third of Normal samples leave [-1, 1].
        self.set_head(actor, torch.zeros(self.action_dim), torch.full((self.action_dim,), 10.0))
        data = self.make_data(1).expand(512).clone()
        with set_exploration_type(ExplorationType.RANDOM):
            action = actor(data)["action"]
        assert action.std(0).min() > 0.8
        assert (action.abs() > 1).any()
        # Default interaction (no context manager) samples too.
        assert not torch.equal(actor(data.clone())["action"], actor(data.clone())["action"])

    def test_outscale_gives_near_zero_initial_mean(self):
        torch.manual_seed(0)
        data = self.make_data(64)
        small = self.make_actor()(data)
        assert small["loc"].abs().max() < 0.05
        # At init the std sits near (max - min) * sigmoid(2) + min.
        expected_std = 0.9 * torch.sigmoid(torch.tensor(2.0)) + 0.1
        torch.testing.assert_close(small["scale"], expected_std.expand_as(small["scale"]), atol=0.02, rtol=0)
        large = self.make_actor(outscale=1.0)(data)
        assert large["loc"].abs().max() > 0.1

    def test_gradients_reach_every_parameter(self):
        torch.manual_seed(0)
        actor = self.make_actor()
        data = self.make_data(2, 3)
        action = actor(data.clone())["action"].detach()
        actor.get_dist(data).log_prob(action).sum().backward()
        for name, parameter in actor.named_parameters():
            assert parameter.grad is not None, name
            assert torch.isfinite(parameter.grad).all(), name
            assert parameter.grad.abs().sum() > 0, name

    def test_state_dict_round_trip(self):
        torch.manual_seed(0)
        source, target = self.make_actor(), self.make_actor()
        target.load_state_dict(source.state_dict())
        data = self.make_data(3)
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            torch.testing.assert_close(target(data.clone())["action"], source(data.clone())["action"])

    def make_imagination_env(self) -> DreamerEnv:
        prior_net = RSSMPriorV3(
            action_shape=(self.action_dim,),
            hidden_dim=8,
            rnn_hidden_dim=self.belief_dim,
            num_categoricals=2,
            num_classes=2,
            action_dim=self.action_dim,
        )
        reward_net = MLP(in_features=self.in_features, out_features=1, num_cells=8, depth=1)
        imagination = WorldModelWrapper(
            TensorDictModule(prior_net, in_keys=["state", "belief", "action"], out_keys=["_", "state", "belief"]),
            TensorDictModule(reward_net, in_keys=["state", "belief"], out_keys=["reward"]),
        )
        env = DreamerEnv(imagination, prior_shape=(self.state_dim,), belief_shape=(self.belief_dim,))
        env.observation_spec = Composite(state=Unbounded(self.state_dim), belief=Unbounded(self.belief_dim))
        env.state_spec = env.observation_spec.clone()
        env.action_spec = Bounded(-1, 1, (self.action_dim,))
        env.reward_spec = Unbounded((1,))
        return env

    def test_drop_in_dreamer_v3_actor_loss(self):
        torch.manual_seed(0)
        actor = self.make_actor()
        value = TensorDictModule(
            MLP(in_features=self.in_features, out_features=1, num_cells=8, depth=1),
            in_keys=["state", "belief"],
            out_keys=["state_value"],
        )
        loss = DreamerV3ActorLoss(
            actor,
            value,
            self.make_imagination_env(),
            use_reinforce=True,
            imagination_horizon=3,
            continuation_model=None,
        )
        loss.make_value_estimator(ValueEstimators.TDLambda, gamma=0.99, lmbda=0.95)
        losses, imagined = loss(self.make_data(5))
        assert imagined["action"].shape == (5, 3, self.action_dim)
        assert torch.isfinite(losses["loss_actor"])
        assert torch.isfinite(losses["actor_entropy"]) and losses["actor_entropy"] != 0
        losses["loss_actor"].backward()
        for name, parameter in actor.named_parameters():
            assert parameter.grad is not None, name
            assert torch.isfinite(parameter.grad).all(), name
        assert all(parameter.grad is None for parameter in value.parameters())

    def test_wrong_input_width(self):
        actor = self.make_actor()
        data = TensorDict({"state": torch.randn(2, self.state_dim), "belief": torch.randn(2, 5)}, [2])
        with pytest.raises(ValueError, match="in_features=12"):
            actor(data)

    @pytest.mark.parametrize(
        "kwargs, error, match",
        [
            ({"in_features": 0}, ValueError, "in_features"),
            ({"action_dim": -1}, ValueError, "action_dim"),
            ({"action_dim": 2.0}, TypeError, "action_dim"),
            ({"depth": 0}, ValueError, "depth"),
            ({"num_cells": 0}, ValueError, "num_cells"),
            ({"min_std": 0.0}, ValueError, "min_std"),
            ({"min_std": 1.0, "max_std": 1.0}, ValueError, "max_std"),
            ({"outscale": -0.1}, ValueError, "outscale"),
            ({"norm_eps": 0.0}, ValueError, "norm_eps"),
            ({"in_keys": []}, ValueError, "in_keys"),
        ],
    )
    def test_bad_arguments(self, kwargs, error, match):
        arguments = {"in_features": self.in_features, "action_dim": self.action_dim, **kwargs}
        with pytest.raises(error, match=match):
            DreamerV3ContinuousActor(arguments.pop("in_features"), arguments.pop("action_dim"), **arguments)


class TestDreamerV3OneHotActor:
    state_dim = 4
    belief_dim = 8
    in_features = state_dim + belief_dim
    num_actions = 5
    num_cells = 16

    def make_actor(self, num_actions=None, **kwargs) -> DreamerV3OneHotActor:
        kwargs.setdefault("depth", 2)
        kwargs.setdefault("num_cells", self.num_cells)
        return DreamerV3OneHotActor(self.in_features, num_actions or self.num_actions, **kwargs)

    make_data = TestDreamerV3ContinuousActor.make_data

    def set_logits(self, actor: DreamerV3OneHotActor, logits: torch.Tensor) -> None:
        """Zero the output layer's weight so that the logits are exactly its bias."""
        weight, bias = list(actor.parameters())[-2:]
        assert weight.shape == (logits.numel(), self.num_cells)
        with torch.no_grad():
            weight.zero_()
            bias.copy_(logits)

    def test_parameter_count_is_the_continuous_trunk_with_a_logits_head(self):
        # 12M sizes, 18 actions (Atari's full set): trunk 2560 -> 256 -> 256 -> 256, then 256 * 18 + 18.
        actor = DreamerV3OneHotActor(2560, 18, depth=3, num_cells=256)
        trunk = (2560 * 256 + 256 + 256) + 2 * (256 * 256 + 256 + 256)
        assert sum(p.numel() for p in actor.parameters()) == trunk + 256 * 18 + 18

    def test_initialisation_is_near_uniform(self):
        # outscale 0.01: logits ~ 0, so p ~ 1 / A and the entropy ~ log A.
        torch.manual_seed(0)
        actor = self.make_actor(num_cells=64)
        data = self.make_data(256)
        policy = actor.get_dist(data)
        assert data["logits"].abs().max() < 0.1
        torch.testing.assert_close(policy.probs, torch.full((256, self.num_actions), 0.2), atol=0.01, rtol=0)
        assert (policy.entropy() > math.log(self.num_actions) - 1e-3).all()
        large = self.make_actor(num_cells=64, outscale=1.0).get_dist(data)
        assert data["logits"].abs().max() > 0.3 and large.entropy().min() < math.log(self.num_actions) - 1e-2

    @pytest.mark.parametrize("batch", [(5,), (2, 3)])
    def test_keys_shapes_and_one_hot_samples(self, batch):
        torch.manual_seed(0)
        out = self.make_actor(return_log_prob=True)(self.make_data(*batch))
        assert set(out.keys()) == {"state", "belief", "logits", "action", "action_log_prob"}
        assert out["action"].shape == out["logits"].shape == (*batch, self.num_actions)
        assert out["action"].dtype == torch.float32
        assert torch.equal(out["action"].sum(-1), torch.ones(batch))
        assert out["action_log_prob"].shape == batch

    def test_distribution_against_the_formula(self):
        actor = self.make_actor(unimix=0.1)
        logits = torch.tensor([2.0, -1.0, 0.5, -30.0, 0.0])
        self.set_logits(actor, logits)
        data = self.make_data(3)
        policy = actor.get_dist(data)
        # The unimix probabilities, log-probabilities and entropy written out in float64.
        softmax = logits.double().exp() / logits.double().exp().sum()
        p = 0.9 * softmax + 0.1 / 5
        torch.testing.assert_close(policy.probs.double(), p.expand(3, -1))
        for action in range(5):
            one_hot = torch.nn.functional.one_hot(torch.tensor(action), 5).float().expand(3, -1)
            torch.testing.assert_close(policy.log_prob(one_hot).double(), p[action].log().expand(3))
        torch.testing.assert_close(policy.entropy().double(), (-(p * p.log()).sum()).expand(3))
        assert p[3] > 0.019  # the mixture keeps the -30 logit's action alive

    @pytest.mark.parametrize("context", DETERMINISTIC, ids=DETERMINISTIC_IDS)
    def test_deterministic_action_is_the_argmax_one_hot(self, context):
        actor = self.make_actor()
        self.set_logits(actor, torch.tensor([0.1, 0.3, 2.0, 0.3, -1.0]))
        with context():
            action = actor(self.make_data(4))["action"]
        assert torch.equal(action, torch.tensor([0.0, 0.0, 1.0, 0.0, 0.0]).expand(4, -1))

    def test_random_samples_follow_the_policy(self):
        torch.manual_seed(0)
        actor = self.make_actor()
        logits = torch.tensor([1.0, 0.0, -1.0, 0.5, -3.0])
        self.set_logits(actor, logits)
        data = self.make_data(1).expand(20_000).clone()
        action = actor(data)["action"]
        softmax = logits.double().softmax(-1)
        torch.testing.assert_close(action.mean(0).double(), 0.99 * softmax + 0.01 / 5, atol=0.012, rtol=0)

    def test_straight_through_sample_value_and_gradient(self):
        torch.manual_seed(0)
        actor = self.make_actor()
        data = self.make_data(6)
        policy = actor.get_dist(data)
        torch.manual_seed(7)
        sample = policy.rsample()
        # The Gumbel sample of the policy's own logits, with the noise written out.
        torch.manual_seed(7)
        uniform = torch.rand(6, self.num_actions).clamp_min(torch.finfo(torch.float32).tiny)
        noise = -(-uniform.log()).log()
        scores = policy.log_probs.detach() + noise
        expected = torch.nn.functional.one_hot(scores.argmax(-1), self.num_actions).float()
        assert torch.equal(sample.detach(), expected)
        # d sum(w * sample) / d logits is the gradient of softmax(log p + g).
        weights = torch.randn(6, self.num_actions)
        (grad,) = torch.autograd.grad((sample * weights).sum(), data["logits"])
        logits = data["logits"].detach().requires_grad_()
        log_p = (0.99 * logits.softmax(-1) + 0.01 / self.num_actions).log()
        (expected,) = torch.autograd.grad(((log_p + noise).softmax(-1) * weights).sum(), logits)
        torch.testing.assert_close(grad, expected)

    def test_multi_discrete_sub_actions(self):
        torch.manual_seed(0)
        actor = self.make_actor((2, 3), return_log_prob=True)
        out = actor(self.make_data(4))
        assert out["action"].shape == (4, 5)
        first, second = out["action"].split((2, 3), -1)
        assert torch.equal(first.sum(-1), torch.ones(4)) and torch.equal(second.sum(-1), torch.ones(4))
        policy = actor.get_dist(out)
        halves = [UnimixOneHotCategorical(part) for part in out["logits"].split((2, 3), -1)]
        torch.testing.assert_close(out["action_log_prob"], halves[0].log_prob(first) + halves[1].log_prob(second))
        torch.testing.assert_close(policy.entropy(), halves[0].entropy() + halves[1].entropy())
        assert actor.action_sizes == (2, 3)

    def test_reinforce_loss_gradient_reaches_every_actor_parameter(self):
        torch.manual_seed(0)
        actor = self.make_actor()
        data = self.make_data(2, 3)
        action = actor(data.clone())["action"].detach()
        policy = actor.get_dist(data)
        (policy.log_prob(action).sum() + 3e-4 * policy.entropy().sum()).backward()
        for name, parameter in actor.named_parameters():
            assert parameter.grad is not None and torch.isfinite(parameter.grad).all(), name
            assert parameter.grad.abs().sum() > 0, name

    def test_nested_keys_and_state_dict(self):
        actor = self.make_actor(
            in_keys=[("latent", "state"), ("latent", "belief")],
            action_key=("agent", "action"),
            logits_key=("agent", "logits"),
        )
        data = TensorDict({"latent": self.make_data(2)}, [2])
        assert actor(data)["agent", "action"].shape == (2, self.num_actions)
        copy = self.make_actor(
            in_keys=[("latent", "state"), ("latent", "belief")],
            action_key=("agent", "action"),
            logits_key=("agent", "logits"),
        )
        copy.load_state_dict(actor.state_dict())
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            assert torch.equal(copy(data.clone())["agent", "action"], actor(data.clone())["agent", "action"])

    def test_concatenates_state_then_belief(self):
        actor = self.make_actor()
        with pytest.raises(ValueError, match="in_features=12"):
            actor(TensorDict({"state": torch.randn(2, 4), "belief": torch.randn(2, 5)}, [2]))

    @pytest.mark.parametrize(
        "kwargs, error, match",
        [
            ({"num_actions": 0}, ValueError, "num_actions"),
            ({"num_actions": ()}, ValueError, "num_actions"),
            ({"num_actions": (2, 0)}, ValueError, "num_actions"),
            ({"num_actions": 2.0}, TypeError, "num_actions"),
            ({"in_features": 0}, ValueError, "in_features"),
            ({"depth": 0}, ValueError, "depth"),
            ({"unimix": 1.0}, ValueError, "unimix"),
            ({"outscale": -1.0}, ValueError, "outscale"),
            ({"in_keys": []}, ValueError, "in_keys"),
        ],
    )
    def test_bad_arguments(self, kwargs, error, match):
        arguments = {"in_features": self.in_features, "num_actions": self.num_actions, **kwargs}
        with pytest.raises(error, match=match):
            DreamerV3OneHotActor(arguments.pop("in_features"), arguments.pop("num_actions"), **arguments)
