from __future__ import annotations

import math
import re

import pytest
import torch
from torchrl.data import Binary, Bounded, Categorical, Composite, MultiCategorical, MultiOneHot, OneHot, Unbounded
from torchrl.modules import DreamerV3ImageEncoder
from torchrl.objectives import DreamerV3Loss
from torchrl.trainers.algorithms import DreamerV3Optimizer

from torchrl_r2 import MODEL_SIZES, DreamerNets, R2DreamerConfig, make_agent, make_sample, method_names
from torchrl_r2.agent import OPTIMIZER_CLASSES
from torchrl_r2.config import OPTIMIZERS
from torchrl_r2.modules import DreamerV3OneHotActor
from torchrl_r2.objectives import (
    BarlowTwinsWorldModelLoss,
    DecoderFreeWorldModelLoss,
    DreamerProUpdater,
    DreamerProWorldModelLoss,
    InfoNCEWorldModelLoss,
    ReconstructionWorldModelLoss,
)
from torchrl_r2.optim import LaProp
from torchrl_r2.settings import BarlowTwinsSettings, DreamerProSettings, WorldModelWeights
from torchrl_r2.stepper import TargetUpdaters

A = 2


def _tiny(method: str = "r2dreamer", *, freeze_prototypes_updates: int = 10_000, **kwargs):
    settings = {"name": method}
    if method == "dreamerpro":
        settings["freeze_prototypes_updates"] = freeze_prototypes_updates
    return R2DreamerConfig(size="tiny", method=settings, imagination_horizon=3, warmup_updates=0, **kwargs)


def _trainable(agent):
    return {name: p for name, p in agent.nets.named_parameters() if p.requires_grad}


class TestMakeAgent:
    @pytest.mark.parametrize("actions", [{"action_dim": A}, {"action_spec": OneHot(4)}], ids=["continuous", "one_hot"])
    @pytest.mark.parametrize("method", method_names())
    def test_updates_change_every_parameter(self, method, actions):
        torch.manual_seed(0)
        # DreamerPro's prototypes train once the freeze is over: after the first update here.
        agent = make_agent(_tiny(method, lr=1e-3, freeze_prototypes_updates=1), **actions)
        before = {name: p.detach().clone() for name, p in _trainable(agent).items()}
        batch = make_sample(agent.config, batch=2, length=4, **actions)
        # Zero-initialised output layers (reward, critic) pass no gradient to their
        # trunks on the first update, so take three.
        for _ in range(3):
            metrics = agent.update(batch)
        unchanged = [n for n, p in _trainable(agent).items() if torch.equal(p.detach(), before[n])]
        assert not unchanged, unchanged
        assert all(torch.isfinite(v).all() for v in metrics.values())
        assert {"loss_actor", "loss_value", "loss_replay_value", "loss_model_reward"} <= set(metrics.keys())
        representation = {
            "r2dreamer": "loss_model_barlow",
            "dreamer": "loss_model_reco",
            "infonce": "loss_model_infonce",
            "dreamerpro": "loss_model_swav",
        }
        terms = {key for key in metrics.keys() if key.startswith("loss_model")}
        assert terms - {
            "loss_model_reward",
            "loss_model_continue",
            "loss_model_dynamic",
            "loss_model_representation",
        } == ({representation[method]} if method in representation else set()) | (
            {"loss_model_temporal", "loss_model_norm"} if method == "dreamerpro" else set()
        )
        assert not batch["replay_context", "state"].requires_grad

    def test_model_loss_classes(self):
        assert isinstance(make_agent(_tiny("r2dreamer"), A).loss_module.model_loss, BarlowTwinsWorldModelLoss)
        assert isinstance(make_agent(_tiny("dreamer"), A).loss_module.model_loss, ReconstructionWorldModelLoss)
        none = make_agent(_tiny("none"), A)
        assert type(none.loss_module.model_loss) is DecoderFreeWorldModelLoss and none.nets.projector is None
        infonce = make_agent(_tiny("infonce"), A)
        assert isinstance(infonce.loss_module.model_loss, InfoNCEWorldModelLoss)
        assert infonce.nets.projector is not None and infonce.model_updater is None
        pro = make_agent(_tiny("dreamerpro"), A)
        assert isinstance(pro.loss_module.model_loss, DreamerProWorldModelLoss)
        assert pro.nets.projector is None and pro.nets.prototype_heads is not None

    def test_dreamer_pro_paper_settings(self):
        agent = make_agent(_tiny("dreamerpro"), A)
        loss = agent.loss_module.model_loss
        assert (loss.temperature, loss.sinkhorn_eps, loss.sinkhorn_iterations) == (0.1, 0.05, 3)
        assert (loss.freeze_prototypes_updates, loss.shift, loss.warm_up) == (10_000, 3, 1)
        assert agent.nets.prototype_heads.prototypes.shape == (2500, 32)
        assert isinstance(agent.model_updater, DreamerProUpdater)
        assert agent.model_updater.eps == pytest.approx(0.95)
        assert isinstance(agent.stepper.target_updater, TargetUpdaters)
        assert agent.stepper.target_updater.updaters == (agent.target_updater, agent.model_updater)
        optimised = {id(p) for g in agent.optimizer.param_groups for p in g["params"]}
        assert {id(p) for p in agent.nets.parameters()} == optimised

    def test_dreamer_pro_prototypes_frozen_then_trained(self):
        agent = make_agent(_tiny("dreamerpro", lr=1e-3, freeze_prototypes_updates=2), A)
        prototypes = agent.nets.prototype_heads.prototypes
        initial = prototypes.detach().clone()
        target = agent.loss_module.model_loss.target_observation_encoder_params.clone()
        batch = make_sample(agent.config, action_dim=A, batch=2, length=4)
        frozen = [agent.update(batch)["prototypes_frozen"].item() for _ in range(2)]
        # Only the in-place re-normalisation touches them while frozen (rounding).
        torch.testing.assert_close(prototypes.detach(), initial, rtol=0, atol=1e-6)
        frozen.append(agent.update(batch)["prototypes_frozen"].item())
        assert frozen == [1.0, 1.0, 0.0]
        assert (prototypes.detach() - initial).abs().max() > 1e-4
        torch.testing.assert_close(prototypes.detach().norm(dim=-1), torch.ones(2500))
        model_loss = agent.loss_module.model_loss
        assert model_loss.update_count.item() == 3
        moved = model_loss.target_observation_encoder_params
        assert any(not torch.equal(v, target[k]) for k, v in moved.items(True, True))

    def test_dreamer_pro_needs_pixels(self):
        agent = make_agent(_tiny("dreamerpro"), A, observation_shape=(7,))
        with pytest.raises(ValueError, match=r"DreamerProWorldModelLoss augments images: .* must be \[B, T, C, H, W\]"):
            agent.update(make_sample(agent.config, A, batch=2, length=4, observation_shape=(7,)))

    def test_is_a_dreamer_v3_loss_with_paper_settings(self):
        agent = make_agent(_tiny(), A)
        loss = agent.loss_module
        assert isinstance(loss, DreamerV3Loss)
        assert loss.replay_value_loss_weight == pytest.approx(0.3)
        assert loss.actor_loss.use_reinforce and loss.actor_loss.entropy_bonus == pytest.approx(3e-4)
        assert loss.actor_loss.value_estimator.gamma.item() == pytest.approx(1 - 1 / 333)
        assert loss.value_loss.value_loss == "two_hot"
        assert loss.value_loss.slow_critic_regularization == pytest.approx(1.0)
        assert agent.target_updater.eps == pytest.approx(0.98)
        group = agent.optimizer.param_groups[0]
        assert (group["lr"], group["eps"], group["agc"]) == (4e-5, 1e-20, 0.3)
        assert agent.nets.prior.recurrent_model == "block_gru" and agent.nets.prior.unimix == 0.01
        assert loss.model_loss.free_bits == 1.0 and loss.model_loss.lambda_representation == 0.1

    def test_authors_maths_by_default(self):
        agent = make_agent(_tiny(), A)
        assert type(agent.optimizer) is LaProp
        assert agent.nets.prior.straight_through == agent.nets.posterior.straight_through == "gumbel"
        assert agent.loss_module.model_loss.unimix == 0.0  # the KL's mixture; sampling keeps 0.01
        assert agent.loss_module.actor_loss.discount_first_step

    @pytest.mark.parametrize("method", method_names())
    def test_kl_unimix_reaches_every_model_loss(self, method):
        # The losses' ``unimix`` is their KL's (the "dreamer" one too); the RSSM samples with its own.
        agent = make_agent(_tiny(method, kl_unimix=0.01), A)
        assert agent.loss_module.model_loss.unimix == 0.01
        assert agent.nets.prior.unimix == agent.nets.posterior.unimix == 0.01

    def test_torchrl_options(self):
        agent = make_agent(
            _tiny(optimizer="torchrl", straight_through="probs", kl_unimix=0.01, discount_first_step=False), A
        )
        assert type(agent.optimizer) is DreamerV3Optimizer
        assert agent.nets.posterior.straight_through == "probs"
        assert not agent.loss_module.actor_loss.discount_first_step
        assert tuple(OPTIMIZER_CLASSES) == OPTIMIZERS
        agent.update(make_sample(agent.config, A, batch=2, length=3))

    @pytest.mark.parametrize(("optimizer", "moves"), [("laprop", True), ("torchrl", False)])
    def test_first_update_during_warm_up(self, optimizer, moves):
        # Warm-up lr * min(1, k / W) moves the parameters at the first update k = 1; TorchRL's
        # lr * (k - 1) / W does not (the default before the authors' optimiser).
        torch.manual_seed(0)
        agent = make_agent(_tiny(optimizer=optimizer).replace(warmup_updates=1000), A)
        before = {name: p.detach().clone() for name, p in _trainable(agent).items()}
        agent.update(make_sample(agent.config, action_dim=A, batch=2, length=4))
        moved = [n for n, p in _trainable(agent).items() if not torch.equal(p.detach(), before[n])]
        assert bool(moved) == moves
        if moves:  # (tests/test_optim.py checks the size of the step: lr / W per entry)
            assert {"encoder.layers.0.weight", "posterior.obs_rnn_to_post_projector.0.weight"} <= set(moved)

    def test_slow_critic_gets_no_gradient_and_follows_ema(self):
        agent = make_agent(_tiny(lr=1e-3), A)
        value_loss = agent.loss_module.value_loss
        slow_before = value_loss.target_value_model_params.clone()
        batch = make_sample(agent.config, action_dim=A, batch=2, length=4)
        for _ in range(3):
            agent.update(batch)
        for name, slow in value_loss.target_value_model_params.items(True, True):
            assert not slow.requires_grad and slow.grad is None, name
        online = value_loss.value_model_params
        moved = [
            k for k, v in value_loss.target_value_model_params.items(True, True) if not torch.equal(v, slow_before[k])
        ]
        assert moved
        for key in moved:
            assert not torch.equal(value_loss.target_value_model_params[key], online[key].data)

    def test_imagination_shares_online_critic_and_dynamics(self):
        agent = make_agent(_tiny(), A)
        loss = agent.loss_module
        optimised = {id(p) for g in agent.optimizer.param_groups for p in g["params"]}
        shared = [*loss.actor_loss.value_model.parameters(), *agent.imagination_env.parameters()]
        assert all(id(p) in optimised for p in shared)
        assert {id(p) for p in agent.nets.parameters()} == optimised

    def test_policy_acts(self):
        from tensordict import TensorDict
        from torchrl.envs.utils import ExplorationType, set_exploration_type

        agent = make_agent(_tiny(), A)
        nets = agent.nets
        td = TensorDict(
            {
                "pixels": torch.randint(0, 255, (4, 3, 64, 64), dtype=torch.uint8),
                "state": torch.zeros(4, nets.state_dim),
                "belief": torch.zeros(4, nets.belief_dim),
                "previous_action": torch.zeros(4, A),
                "is_init": torch.ones(4, 1, dtype=torch.bool),
            },
            [4],
        )
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            out = agent.policy(td.clone())
        assert out["action"].shape == (4, A) and out["action"].abs().max() < 1
        assert out["next", "previous_action"].shape == (4, A)
        assert out["next", "belief"].shape == (4, nets.belief_dim)

    @pytest.mark.parametrize("method", ["r2dreamer", "infonce", "dreamerpro"])
    def test_state_dict_round_trip(self, method):
        agent = make_agent(_tiny(method, lr=1e-3), A)
        agent.update(make_sample(agent.config, action_dim=A, batch=2, length=4))
        other = make_agent(_tiny(method, lr=1e-3), A)
        other.load_state_dict(agent.state_dict())
        state, restored = agent.loss_module.state_dict(), other.loss_module.state_dict()
        assert state.keys() == restored.keys()
        for key in state:
            torch.testing.assert_close(state[key], restored[key], msg=key)
        assert other.optimizer.param_groups[0]["step"] == 1
        if method == "dreamerpro":
            assert other.loss_module.model_loss.update_count.item() == 1

    def test_world_model_fits_a_fixed_batch(self):
        torch.manual_seed(0)
        agent = make_agent(_tiny(lr=1e-3), A)
        batch = make_sample(agent.config, action_dim=A, batch=4, length=8)

        def world_model_loss(metrics):
            return sum(v for k, v in metrics.items() if k.startswith("loss_model_")).item()

        losses = [world_model_loss(agent.update(batch)) for _ in range(25)]
        assert losses[-1] < 0.7 * losses[0], losses

    def test_proprio_observations(self):
        agent = make_agent(_tiny(), A, observation_shape=(7,))
        assert agent.nets.observation_key == "observation"
        metrics = agent.update(make_sample(agent.config, A, batch=2, length=4, observation_shape=(7,)))
        assert torch.isfinite(metrics["loss_model_barlow"])

    def test_torchrl_encoder_option(self):
        agent = make_agent(_tiny(encoder="torchrl"), A)
        assert isinstance(agent.nets.encoder, DreamerV3ImageEncoder)
        agent.update(make_sample(agent.config, A, batch=2, length=3))


class TestDiscreteActions:
    """The one-hot actor behind make_agent(action_spec=...): the learner and the acting policy."""

    @pytest.mark.parametrize(
        "spec, width, sizes",
        [
            (OneHot(6), 6, (6,)),
            (Categorical(6), 6, (6,)),
            (MultiOneHot([2, 3]), 5, (2, 3)),
            (MultiCategorical([2, 3]), 5, (2, 3)),
        ],
    )
    def test_spec_picks_the_head(self, spec, width, sizes):
        agent = make_agent(_tiny(), action_spec=spec)
        assert agent.nets.action_dim == width and agent.nets.action_space.sizes == sizes
        assert agent.nets.prior.action_shape == (width,)
        imagination = agent.imagination_env.action_spec
        assert imagination.shape == (width,) and imagination.dtype == torch.float32
        assert isinstance(agent.nets.actor, DreamerV3OneHotActor)
        metrics = agent.update(make_sample(agent.config, action_spec=spec, batch=2, length=3))
        assert torch.isfinite(metrics["loss_actor"])
        # The categorical's entropy, near the uniform's at the start (weighted by the imagined discounts).
        assert 0 < metrics["actor_entropy"] <= sum(math.log(n) for n in sizes)

    def test_bounded_spec_is_the_continuous_actor(self):
        torch.manual_seed(0)
        by_spec = make_agent(_tiny(), action_spec=Bounded(-1.0, 1.0, shape=(A,)))
        torch.manual_seed(0)
        by_dim = make_agent(_tiny(), A)
        assert type(by_spec.nets.actor).__name__ == "DreamerV3ContinuousActor"
        for (name, ours), theirs in zip(by_spec.nets.state_dict().items(), by_dim.nets.state_dict().values()):
            assert torch.equal(ours, theirs), name

    def test_policy_acts_with_one_hots(self):
        from tensordict import TensorDict
        from torchrl.envs.utils import ExplorationType, set_exploration_type

        agent = make_agent(_tiny(), action_spec=MultiOneHot([2, 3]))
        nets = agent.nets
        td = TensorDict(
            {
                "pixels": torch.randint(0, 255, (4, 3, 64, 64), dtype=torch.uint8),
                "state": torch.zeros(4, nets.state_dim),
                "belief": torch.zeros(4, nets.belief_dim),
                "previous_action": torch.zeros(4, 5),
                "is_init": torch.ones(4, 1, dtype=torch.bool),
            },
            [4],
        )
        for exploration in (ExplorationType.RANDOM, ExplorationType.DETERMINISTIC):
            with torch.no_grad(), set_exploration_type(exploration):
                out = agent.policy(td.clone())
            first, second = out["action"].split((2, 3), -1)
            assert torch.equal(first.sum(-1), torch.ones(4)) and torch.equal(second.sum(-1), torch.ones(4))
            assert torch.equal(out["next", "previous_action"], out["action"])

    @pytest.mark.parametrize(
        "spec, name",
        [
            (Unbounded(3), "UnboundedContinuous"),
            (Binary(3), "Binary"),
            (Bounded(0, 3, shape=(1,), dtype=torch.int64), "BoundedDiscrete"),
            (Composite(), "Composite"),
        ],
    )
    def test_unsupported_spec_is_one_clear_error(self, spec, name):
        with pytest.raises(
            TypeError,
            match=f"Bounded \\(float, continuous\\), OneHot, Categorical, MultiOneHot or MultiCategorical; got {name}",
        ):
            make_agent(_tiny(), action_spec=spec)

    def test_action_dim_or_spec(self):
        with pytest.raises(ValueError, match="either action_dim .* or action_spec .*, not both"):
            make_agent(_tiny(), 2, action_spec=OneHot(2))
        with pytest.raises(ValueError, match="not neither"):
            make_agent(_tiny())
        with pytest.raises(ValueError, match="action_dim must be a positive integer, got 0"):
            make_agent(_tiny(), 0)

    def test_make_sample_draws_uniform_one_hots(self):
        sample = make_sample(
            _tiny(),
            action_spec=MultiCategorical([2, 3]),
            batch=200,
            length=5,
            generator=torch.Generator().manual_seed(0),
        )
        action = sample["action"]
        assert action.shape == (200, 5, 5) and action.dtype == torch.float32
        first, second = action.split((2, 3), -1)
        assert torch.equal(first.sum(-1), torch.ones(200, 5)) and torch.equal(second.sum(-1), torch.ones(200, 5))
        torch.testing.assert_close(second.mean((0, 1)), torch.full((3,), 1 / 3), atol=0.03, rtol=0)


class TestParameterCounts:
    """Counts at the paper's 12M size with walker's A = 6, as the authors' ``Dreamer`` prints them."""

    @pytest.mark.parametrize(
        ("method", "total"),
        [
            ("r2dreamer", 11_843_595),
            ("dreamer", 10_494_158),
            # Same projector as R2-Dreamer (the authors' networks.Projector).
            ("infonce", 11_843_595),
            # No projector; 2500 x 32 prototypes, Linear(1024, 32) and Linear(2560, 32) with
            # biases (the authors' model.dreamer_pro settings): 11,843,595 - 2,621,440 + 194,752.
            # The reference's printed total also counts its frozen EMA encoder and projection (+253,216).
            ("dreamerpro", 9_416_907),
        ],
    )
    def test_12m_matches_reference(self, method, total):
        with torch.device("meta"):
            nets = DreamerNets(R2DreamerConfig(size="12M", method=method), action_dim=6)
        counts = nets.parameter_counts()
        assert sum(counts.values()) == total, counts
        assert counts["encoder"] == 220_416
        assert counts["prior"] + counts["posterior"] == 5_979_648
        assert (counts["reward"], counts["cont"], counts["actor"], counts["value"]) == (
            721_407,
            656_129,
            791_052,
            853_503,
        )

    def test_all_sizes_build(self):
        for size in MODEL_SIZES:
            with torch.device("meta"):
                nets = DreamerNets(R2DreamerConfig(size=size), action_dim=6)
            assert nets.belief_dim == MODEL_SIZES[size].deter


class TestConfig:
    @pytest.mark.parametrize(
        ("field", "value", "message"),
        [
            ("size", "13M", "size='13M' is unknown"),
            ("method", "vae", "model.method='vae' is unknown"),
            ("encoder", "resnet", "encoder='resnet'"),
            ("r2dreamer.lambda_barlow", -1.0, "BarlowTwinsSettings.lambda_barlow must be >= 0"),
            ("lmbda", 1.5, "lmbda must be in"),
            ("imagination_horizon", 0, "imagination_horizon must be >= 1"),
            ("actor_min_std", 2.0, "actor_min_std < actor_max_std"),
            ("infonce.lambda_infonce", -1.0, "InfoNCESettings.lambda_infonce must be >= 0"),
            (
                "dreamer.lambda_reconstruction",
                float("nan"),
                "ReconstructionSettings.lambda_reconstruction must be finite, got nan",
            ),
            ("dreamerpro.sinkhorn_eps", 0.0, "DreamerProSettings.sinkhorn_eps must be > 0"),
            ("dreamerpro.num_prototypes", 0, "DreamerProSettings.num_prototypes must be >= 1"),
            ("dreamerpro.target_encoder_tau", 0.0, "DreamerProSettings.target_encoder_tau must be in (0, 1]"),
            ("dreamerpro.shift", -1, "DreamerProSettings.shift must be >= 0"),
            ("dreamerpro.temperature", float("inf"), "DreamerProSettings.temperature must be finite, got inf"),
            (
                "loss_weights.loss_model_reward",
                float("nan"),
                "model.loss_weights.loss_model_reward must be finite, got nan",
            ),
            ("straight_through", "st", "straight_through='st' is unknown; choose one of ('gumbel', 'probs')"),
            ("optimizer", "adam", "optimizer='adam' is unknown; choose one of ('laprop', 'torchrl')"),
            ("kl_unimix", 1.0, "kl_unimix must be in [0, 1), got 1.0"),
        ],
    )
    def test_bad_values(self, field, value, message):
        settings, _, name = field.rpartition(".")
        if settings in ("", "loss_weights"):
            given = {settings: {name: value}} if settings else {name: value}
        else:  # a method's setting
            given = {"method": {"name": settings, name: value}}
        with pytest.raises(ValueError, match=re.escape(message)):
            R2DreamerConfig(**given)

    def test_the_method_is_its_settings(self):
        config = R2DreamerConfig(method={"name": "dreamerpro", "num_prototypes": 64})
        assert config.method == DreamerProSettings(num_prototypes=64)
        assert R2DreamerConfig().method == BarlowTwinsSettings()
        assert config.replace(method="r2dreamer").method == BarlowTwinsSettings()
        with pytest.raises(
            TypeError, match=r"model.method \(dreamerpro\) has no field 'shfit'; its fields are \['name'"
        ):
            R2DreamerConfig(method={"name": "dreamerpro", "shfit": 2})
        with pytest.raises(TypeError, match=r'model.method needs a "name"'):
            R2DreamerConfig(method={"num_prototypes": 2})
        with pytest.raises(TypeError, match=r"model.method must be a method's settings \(a MethodSettings\), its name"):
            R2DreamerConfig(method=1.0)
        with pytest.raises(
            ValueError, match=r"BarlowTwinsSettings.name is the method's name, 'r2dreamer'; got 'dreamer'"
        ):
            BarlowTwinsSettings(name="dreamer")
        # A nested field changed after construction is checked again by validate().
        config.method.shift = -2
        with pytest.raises(ValueError, match="DreamerProSettings.shift must be >= 0, got -2"):
            config.validate()

    def test_one_loss_weight_table(self):
        config = R2DreamerConfig(loss_weights={"loss_model_representation": 0.2}, kl_unimix=0.01)
        assert config.world_model_weights == WorldModelWeights(lambda_representation=0.2, kl_unimix=0.01)
        assert R2DreamerConfig().world_model_weights == WorldModelWeights()
        table = config.loss_weight_table()
        assert table == {
            "loss_model_reward": 1.0,
            "loss_model_continue": 1.0,
            "loss_model_dynamic": 1.0,
            "loss_model_representation": 0.2,
            "loss_actor": 1.0,
            "loss_value": 1.0,
            "loss_replay_value": 0.3,
            "loss_model_barlow": 0.05,
        }
        with pytest.raises(TypeError, match=r"model.loss_weights has no entry 'loss_model_rewrd'"):
            R2DreamerConfig(loss_weights={"loss_model_rewrd": 1.0})

    @pytest.mark.parametrize("method", method_names())
    def test_every_loss_term_has_exactly_one_weight(self, method):
        config = _tiny(method)
        metrics = make_agent(config, A).update(make_sample(config, A, batch=2, length=4))
        assert {key for key in metrics.keys() if key.startswith("loss_")} == set(config.loss_weight_table())

    def test_a_term_without_a_weight_is_refused(self):
        agent = make_agent(_tiny(), A)
        del agent.loss_module.weights["loss_model_barlow"]
        with pytest.raises(ValueError, match=r"terms without a weight: \['loss_model_barlow'\]"):
            agent.update(make_sample(agent.config, A, batch=2, length=4))

    def test_the_actor_and_critic_weights_scale_their_terms(self):
        config = _tiny(lr=1e-3)
        batch = make_sample(config, A, batch=2, length=4, generator=torch.Generator().manual_seed(0))
        torch.manual_seed(0)
        plain = make_agent(config, A).loss_module(batch)
        torch.manual_seed(0)
        weights = {"loss_actor": 2.0, "loss_value": 0.5, "loss_replay_value": 0.0}
        weighted = make_agent(config.replace(loss_weights=weights), A).loss_module(batch)
        torch.testing.assert_close(weighted["loss_actor"], 2.0 * plain["loss_actor"])
        torch.testing.assert_close(weighted["loss_value"], 0.5 * plain["loss_value"])
        assert float(weighted["loss_replay_value"]) == 0.0

    def test_discount_first_step_must_be_bool(self):
        with pytest.raises(TypeError, match="discount_first_step must be a bool, got 1"):
            R2DreamerConfig(discount_first_step=1)

    def test_replace_validates(self):
        with pytest.raises(ValueError, match="lr must be > 0"):
            R2DreamerConfig().replace(lr=0.0)
