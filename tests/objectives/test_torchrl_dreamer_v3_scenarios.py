"""TorchRL's ``TestDreamerV3`` scenarios, run with TorchRL's losses (the control) and ours.

Each scenario of TorchRL's ``test/objectives/test_dreamer_v3.py`` (pytorch/rl main
ae9719f) that uses the model loss or the actor loss is written here once, with its
assertions, and parametrised over the class that computes it:

- ``torchrl``: TorchRL's ``DreamerV3ModelLoss`` / ``DreamerV3ActorLoss`` (the control);
- ``reconstruction`` / ``barlow`` / ``imagination``: ours, with the arguments as the
  scenario writes them (our defaults are the authors');
- ``*-torchrl``: ours from ``with_torchrl_defaults`` with the same arguments. These
  must also return what TorchRL's class returns on the same input and noise: the same
  ``loss_*`` entries (values, shapes), the same output keys and shapes, except the
  decoder's ``loss_model_reco``, which the Barlow Twins loss replaces with
  ``loss_model_barlow``.

The Barlow Twins cases make the scenario's one documented edit
(``docs/torchrl_script.md``): the decoder's settings go with the decoder, and
``loss_model_barlow`` is read where the scenario reads ``loss_model_reco``; the
decoder-only scenarios (``sums_only_event_dims``, ``reco_l1``) do not apply to them.
A scenario that runs differently with our defaults, on purpose, states how in
:data:`DIFFERENCES` (each is a row of the table in ``docs/torchrl_script.md``) and
checks that it still does.
"""

from __future__ import annotations

from contextlib import contextmanager
from copy import deepcopy
from dataclasses import dataclass

import pytest
import torch
import torchrl_dreamer_v3_fixtures as fx
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.objectives import DreamerV3ActorLoss, DreamerV3ModelLoss, DreamerV3ValueLoss, symlog
from torchrl.objectives.dreamer_v3 import _match_trailing_dim
from torchrl.objectives.utils import SoftUpdate, ValueEstimators
from torchrl.trainers.algorithms import DreamerV3OptimizationStepper, DreamerV3Optimizer

from torchrl_r2.objectives import BarlowTwinsWorldModelLoss, ImaginationActorLoss, ReconstructionWorldModelLoss
from torchrl_r2.objectives.model_terms import DECODER_ARGUMENTS
from torchrl_r2.stepper import R2DreamerStepper

#: Detached diagnostics our world-model losses add next to the ``loss_*`` entries.
DIAGNOSTICS = {"kl_dynamic", "kl_representation", "barlow_invariance", "barlow_redundancy"}


@dataclass(frozen=True)
class Difference:
    """How a scenario runs with our defaults, on purpose: the error it raises, or the assertion that fails."""

    error: type[BaseException]
    match: str
    reason: str


_CONTINUE_HEAD = Difference(
    KeyError,
    # (a KeyError's text is its message's repr: quotes may come escaped)
    r"continue_pred\W+ is missing; it should be written by the world model\W+s continue head",
    "lambda_continue=1.0 (the authors' default; TorchRL's is 0.0) trains a continue head, which the scenario's "
    "world model lacks; TorchRL skips a term without its inputs, ours raises",
)
_TERMINAL_FLAG = Difference(
    KeyError,
    r"terminated\W+ and its fallback \W+next\W+done\W+ are both missing",
    "lambda_continue=1.0 (the authors' default) needs the sample's terminal flags, which the scenario has not",
)
#: Scenarios that run the world model without a continue head and leave ``lambda_continue`` at its default.
_WITHOUT_CONTINUE = [
    "output_keys",
    "backward",
    "reference_kl_keys",
    "detach_output",
    "legacy_reward_logits_warn",
    "nested_reward_logits_key",
    "no_continue_by_default",
    "real_rssm",
    "reco_l1",
]
#: (scenario, case id) -> the documented difference. Empty cells run as TorchRL's.
DIFFERENCES: dict[tuple[str, str], Difference] = {
    **{(scenario, case): _CONTINUE_HEAD for scenario in _WITHOUT_CONTINUE for case in ("reconstruction", "barlow")},
    ("sums_only_event_dims", "reconstruction"): _TERMINAL_FLAG,
}


@dataclass(frozen=True)
class Case:
    """One class that runs the scenarios: TorchRL's, or ours with the authors' or TorchRL's defaults."""

    id: str
    loss_class: type
    torchrl_defaults: bool = False

    @property
    def is_control(self) -> bool:
        return self.loss_class in (DreamerV3ModelLoss, DreamerV3ActorLoss)

    @property
    def has_decoder(self) -> bool:
        return self.loss_class is not BarlowTwinsWorldModelLoss

    @property
    def representation_key(self) -> str:
        return "loss_model_reco" if self.has_decoder else "loss_model_barlow"

    def build(self, *modules, **kwargs):
        """The loss over ``modules`` with the scenario's ``kwargs`` (less the decoder's, without a decoder)."""
        if not self.has_decoder:
            kwargs = {name: value for name, value in kwargs.items() if name not in DECODER_ARGUMENTS}
        if self.torchrl_defaults:
            return self.loss_class.with_torchrl_defaults(*modules, **kwargs)
        return self.loss_class(*modules, **kwargs)

    @contextmanager
    def runs(self, scenario: str):
        """Run a scenario's body: as TorchRL's, or raising the documented :class:`Difference`."""
        difference = DIFFERENCES.get((scenario, self.id))
        if difference is None:
            yield
            return
        with pytest.raises(difference.error, match=difference.match):
            yield


MODEL_CASES = [
    Case("torchrl", DreamerV3ModelLoss),
    Case("reconstruction", ReconstructionWorldModelLoss),
    Case("barlow", BarlowTwinsWorldModelLoss),
    Case("reconstruction-torchrl", ReconstructionWorldModelLoss, torchrl_defaults=True),
    Case("barlow-torchrl", BarlowTwinsWorldModelLoss, torchrl_defaults=True),
]
DECODER_CASES = [case for case in MODEL_CASES if case.has_decoder]
ACTOR_CASES = [
    Case("torchrl", DreamerV3ActorLoss),
    Case("imagination", ImaginationActorLoss),
    Case("imagination-torchrl", ImaginationActorLoss, torchrl_defaults=True),
]


def _ids(cases):
    return [case.id for case in cases]


def _squared_gradients(parameters) -> float:
    return sum(p.grad.pow(2).sum().item() for p in parameters if p.grad is not None)


def _assert_same_entries(case: Case, ours: TensorDict, theirs: TensorDict) -> None:
    """``ours`` has TorchRL's ``loss_*`` entries with its values and shapes (the decoder's excepted)."""
    replaced = set() if case.has_decoder else {"loss_model_reco"}
    added = set() if case.has_decoder else {"loss_model_barlow"}
    assert set(ours.keys()) - DIAGNOSTICS == (set(theirs.keys()) - replaced) | added
    for key in set(theirs.keys()) - replaced:
        assert ours[key].shape == theirs[key].shape, key
        torch.testing.assert_close(ours[key], theirs[key], rtol=1e-5, atol=1e-6, msg=key)


def _assert_same_tensordict(ours: TensorDict, theirs: TensorDict, values: bool = True) -> None:
    """The same keys, shapes, dtypes and gradient tracking (and ``values``)."""
    assert set(ours.keys(True, True)) == set(theirs.keys(True, True))
    for key, value in theirs.items(True, True):
        mine = ours[key]
        assert (mine.shape, mine.dtype, mine.requires_grad) == (value.shape, value.dtype, value.requires_grad), key
        if values:
            torch.testing.assert_close(mine, value, rtol=1e-5, atol=1e-6, msg=str(key))


def run_model_loss(case: Case, world_model, data: TensorDict, set_keys=None, **kwargs):
    """``(loss, losses, output)`` of ``case``'s loss on ``data``; with TorchRL's defaults, checked against TorchRL."""
    loss = case.build(world_model, **kwargs)
    if set_keys:
        loss.set_keys(**set_keys)
    torch.manual_seed(0)
    losses, output = loss(data)
    if case.torchrl_defaults:
        reference = DreamerV3ModelLoss(world_model, **kwargs)
        if set_keys:
            reference.set_keys(**set_keys)
        torch.manual_seed(0)
        reference_losses, reference_output = reference(data)
        _assert_same_entries(case, losses, reference_losses)
        _assert_same_tensordict(output, reference_output)
    return loss, losses, output


@pytest.mark.parametrize("case", MODEL_CASES, ids=_ids(MODEL_CASES))
class TestModelLossScenarios:
    def test_reset_parameters_recursive(self, case):
        loss = case.build(fx.stub_world_model(), num_reward_bins=fx.SIZES.bins)
        with case.runs("reset_parameters_recursive"):
            with torch.no_grad():
                for parameter in loss.world_model.parameters():
                    parameter += 1000
            shifted = [p.detach().clone() for p in loss.world_model.parameters()]
            # LossModule's rule: the modules held outside ``_modules`` are reset; the
            # world model is a submodule, so (in TorchRL's loss too) it keeps its values.
            held = {id(p) for m in vars(loss).values() if isinstance(m, torch.nn.Module) for p in m.parameters()}
            loss.reset_parameters_recursive()
            for parameter, old in zip(loss.world_model.parameters(), shifted):
                assert (parameter != old).any() == (id(parameter) in held)

    @pytest.mark.parametrize("two_hot", [True, False])
    @pytest.mark.parametrize("weight", [1.0, 0.0])
    def test_output_keys(self, case, two_hot, weight):
        with case.runs("output_keys"):
            _, losses, _ = run_model_loss(
                case,
                fx.stub_world_model(two_hot),
                fx.world_model_data(),
                lambda_kl=weight,
                lambda_reco=weight,
                lambda_reward=weight,
                reward_two_hot=two_hot,
                num_reward_bins=fx.SIZES.bins,
            )
            for key in ("loss_model_kl", case.representation_key, "loss_model_reward"):
                assert losses[key].shape == (1,), key

    def test_backward(self, case):
        with case.runs("backward"):
            loss, losses, _ = run_model_loss(
                case, fx.stub_world_model(), fx.world_model_data(), num_reward_bins=fx.SIZES.bins
            )
            sum(losses[k] for k in ("loss_model_kl", case.representation_key, "loss_model_reward")).backward()
            assert _squared_gradients(loss.parameters()) > 0
            for name, parameter in loss.named_parameters():
                if parameter.grad is not None:
                    assert parameter.grad.isfinite().all(), name

    def test_reference_kl_keys(self, case):
        with case.runs("reference_kl_keys"):
            _, losses, _ = run_model_loss(
                case,
                fx.stub_world_model(),
                fx.world_model_data(),
                kl_mode="separate",
                lambda_dynamic=1.0,
                lambda_representation=0.1,
                unimix=0.01,
                free_bits=0.0,
                num_reward_bins=fx.SIZES.bins,
            )
            assert "loss_model_kl" not in losses.keys()
            assert losses["loss_model_dynamic"].shape == losses["loss_model_representation"].shape == (1,)
            (losses["loss_model_dynamic"] + losses["loss_model_representation"]).backward()

    def test_tensor_keys(self, case):
        loss = case.build(fx.stub_world_model(), num_reward_bins=fx.SIZES.bins)
        names = ["reward", "reward_logits", "true_reward", "prior_logits", "posterior_logits", "pixels"]
        names += ["reco_pixels"] if case.has_decoder else []
        with case.runs("tensor_keys"):
            with pytest.raises(ValueError):
                deepcopy(loss).set_keys(unknown_key="test2")
            assert all(getattr(loss.tensor_keys, name) == name for name in names)
            one_by_one, at_once = deepcopy(loss), deepcopy(loss)
            for name in names:
                one_by_one.set_keys(**{name: "test1"})
            at_once.set_keys(**dict.fromkeys(names, "test1"))
            for renamed in (one_by_one, at_once):
                assert all(getattr(renamed.tensor_keys, name) == "test1" for name in names)

    @pytest.mark.parametrize("detach_output", [True, False])
    def test_detach_output(self, case, detach_output):
        with case.runs("detach_output"):
            _, _, output = run_model_loss(
                case,
                fx.stub_world_model(),
                fx.world_model_data(),
                num_reward_bins=fx.SIZES.bins,
                detach_output=detach_output,
            )
            assert output["next", "posterior_logits"].requires_grad is not detach_output

    def test_legacy_reward_logits_warn(self, case):
        with case.runs("legacy_reward_logits_warn"):
            with pytest.warns(DeprecationWarning, match="removed in v0.16"):
                run_model_loss(
                    case,
                    fx.LegacyRewardLogits(fx.stub_world_model()),
                    fx.world_model_data(),
                    num_reward_bins=fx.SIZES.bins,
                )

    def test_nested_reward_logits_key(self, case):
        with case.runs("nested_reward_logits_key"):
            run_model_loss(
                case,
                fx.NestedRewardLogits(fx.stub_world_model()),
                fx.world_model_data(),
                set_keys={"reward_logits": ("predictions", "reward_logits")},
                num_reward_bins=fx.SIZES.bins,
            )

    def test_no_continue_by_default(self, case):
        with case.runs("no_continue_by_default"):
            _, losses, _ = run_model_loss(
                case, fx.stub_world_model(), fx.world_model_data(), num_reward_bins=fx.SIZES.bins
            )
            assert "loss_model_continue" not in losses.keys()

    def test_continue_term(self, case):
        world_model = fx.WithContinueHead(fx.stub_world_model())
        data = fx.world_model_data()
        # Non-zero latents: the continue head's weight gets a gradient.
        data["state"], data["belief"] = torch.randn_like(data["state"]), torch.randn_like(data["belief"])
        data["next", "done"][0, 0] = True  # done without terminated: the target stays 0.75
        with case.runs("continue_term"):
            _, losses, output = run_model_loss(
                case,
                world_model,
                data,
                lambda_continue=1.0,
                continue_target_scale=0.75,
                num_reward_bins=fx.SIZES.bins,
            )
            target = (~data["next", "terminated"]).float() * 0.75
            expected = torch.nn.functional.binary_cross_entropy_with_logits(output["next", "continue_pred"], target)
            torch.testing.assert_close(losses["loss_model_continue"].squeeze(), expected)
            losses["loss_model_continue"].backward()
            assert world_model.continue_head.weight.grad.abs().sum() > 0
            assert data.shape == (fx.B, fx.T)

    def test_real_rssm(self, case):
        world_model = fx.rssm_world_model()
        with case.runs("real_rssm"):
            _, losses, _ = run_model_loss(case, world_model, fx.world_model_data(), num_reward_bins=fx.SIZES.bins)
            sum(losses[k] for k in ("loss_model_kl", case.representation_key, "loss_model_reward")).backward()
            assert _squared_gradients(world_model.prior.parameters()) > 0
            assert _squared_gradients(world_model.posterior.parameters()) > 0


@pytest.mark.parametrize("case", DECODER_CASES, ids=_ids(DECODER_CASES))
class TestReconstructionScenarios:
    def test_sums_only_event_dims(self, case):
        target = torch.ones(fx.B, fx.T, 4)
        logits = torch.zeros(fx.B, fx.T, fx.SIZES.categoricals, fx.SIZES.classes)
        data = TensorDict(
            {
                "next": {
                    "pixels": target,
                    "reco_pixels": torch.zeros_like(target),
                    "prior_logits": logits,
                    "posterior_logits": logits.clone(),
                    "reward": torch.zeros(fx.B, fx.T, 1),
                }
            },
            [fx.B, fx.T],
        )
        # A world model that reads the true reward the loss moved aside.
        world_model = TensorDictModule(
            torch.zeros_like, in_keys=[("next", "true_reward")], out_keys=[("next", "reward")]
        )
        with case.runs("sums_only_event_dims"):
            _, losses, _ = run_model_loss(
                case, world_model, data, reward_two_hot=False, free_bits=0.0, global_average=False
            )
            torch.testing.assert_close(losses["loss_model_reco"].squeeze(), 4 * symlog(torch.tensor(1.0)).square())

    def test_reco_l1(self, case):
        with case.runs("reco_l1"):
            _, losses, _ = run_model_loss(
                case, fx.stub_world_model(), fx.world_model_data(), reco_loss="l1", num_reward_bins=fx.SIZES.bins
            )
            losses["loss_model_reco"].backward()


def run_actor_loss(case: Case, actor, value, env, data: TensorDict, estimator=None, before=None, **kwargs):
    """``(loss, losses, imagined)`` of ``case``'s actor loss; with TorchRL's defaults, checked against TorchRL's.

    ``estimator`` is ``(value_type, hyperparameters)`` for ``make_value_estimator``;
    ``before(loss)`` prepares each loss (its statistics) before it runs.
    """
    losses = []
    cases = [case, Case("torchrl", DreamerV3ActorLoss)] if case.torchrl_defaults else [case]
    for each in cases:
        loss = each.build(actor, value, env, **kwargs)
        if estimator is not None:
            loss.make_value_estimator(estimator[0], **estimator[1])
        if before is not None:
            before(loss)
        torch.manual_seed(0)
        losses.append((loss, *loss(data)))
    if case.torchrl_defaults:
        (_, ours, imagined), (_, theirs, reference) = losses
        assert set(ours.keys()) == set(theirs.keys())
        for key, value in theirs.items():
            assert ours[key].shape == value.shape, key
            torch.testing.assert_close(ours[key], value, rtol=1e-5, atol=1e-6, msg=key)
        _assert_same_tensordict(imagined, reference)
    return losses[0]


@pytest.mark.parametrize("case", ACTOR_CASES, ids=_ids(ACTOR_CASES))
class TestActorLossScenarios:
    @pytest.mark.parametrize("horizon", [3, 5])
    @pytest.mark.parametrize("discount_loss", [True, False])
    @pytest.mark.parametrize("estimator", [ValueEstimators.TD0, ValueEstimators.TD1, ValueEstimators.TDLambda, None])
    def test_actor_loss(self, case, horizon, discount_loss, estimator):
        with case.runs("actor_loss"):
            loss, losses, _ = run_actor_loss(
                case,
                fx.actor(),
                fx.value_model(),
                fx.imagination_env(),
                fx.actor_data(),
                estimator=None if estimator is None else (estimator, {}),
                imagination_horizon=horizon,
                discount_loss=discount_loss,
            )
            assert losses["loss_actor"].numel() == 1
            losses["loss_actor"].backward()
            assert _squared_gradients(loss.parameters()) > 0

    def test_continuation_lambda_and_weights(self, case):
        actor, value = fx.actor(log_prob=True), fx.value_model()
        continuation = TensorDictModule(
            fx.ConstantContinuation(), in_keys=["state", "belief"], out_keys=["continuation"]
        )
        with case.runs("continuation_lambda_and_weights"):
            loss, losses, imagined = run_actor_loss(
                case,
                actor,
                value,
                fx.imagination_env(),
                fx.actor_data(),
                estimator=(ValueEstimators.TDLambda, {"gamma": 1.0, "lmbda": 0.5}),
                continuation_model=continuation,
                imagination_horizon=3,
                discount_loss=True,
                entropy_bonus=0.0,
                use_reinforce=True,
                return_normalization=False,
            )
            reward = torch.tensor([[[1.0], [2.0], [3.0]]])
            torch.testing.assert_close(
                loss.lambda_target(reward, 10 * reward, torch.full_like(reward, 0.5)),
                torch.tensor([[[6.375], [11.5], [18.0]]]),
            )
            # The first imagined state is weighted by its own continuation.
            torch.testing.assert_close(imagined["discount_weight"][0, :, 0], torch.tensor([0.5, 0.25, 0.125]))
            next_continuation = imagined["next", "continuation"]
            torch.testing.assert_close(next_continuation, torch.full_like(next_continuation, 0.5))
            assert not imagined["discount_weight"].requires_grad
            parameters = tuple(actor.parameters())
            gradients = torch.autograd.grad(losses["loss_actor"], parameters, retain_graph=True)
            # REINFORCE from the imagined data alone.
            policy = actor.get_dist(imagined.select(*actor.in_keys, strict=False).detach())
            log_prob = _match_trailing_dim(policy.log_prob(imagined["action"].detach()), imagined["lambda_target"])
            baseline = value(imagined.select(*value.in_keys, strict=False))["state_value"]
            advantage = (imagined["lambda_target"] - baseline).detach()
            expected = torch.autograd.grad(-(imagined["discount_weight"] * log_prob * advantage).mean(), parameters)
            for actual, wanted in zip(gradients, expected):
                torch.testing.assert_close(actual, wanted)
            DreamerV3ValueLoss(value, discount_loss=True, actor_loss=loss)(imagined.detach())

    def test_categorical_value_exposes_decoded_value(self, case):
        value = fx.value_model(bins=fx.SIZES.bins)
        data = value(fx.value_data())
        assert data["state_value_logits"].shape[-1] == fx.SIZES.bins and data["state_value"].shape[-1] == 1
        with case.runs("categorical_value_exposes_decoded_value"):
            _, losses, imagined = run_actor_loss(
                case,
                fx.actor(),
                value,
                fx.imagination_env(),
                fx.actor_data(),
                estimator=(ValueEstimators.TDLambda, {}),
                imagination_horizon=3,
            )
            assert losses["loss_actor"].ndim == 0
            assert imagined["lambda_target"].shape[-1] == 1

    def test_reinforce(self, case):
        actor = fx.actor(log_prob=True)
        with case.runs("reinforce"):
            _, losses, _ = run_actor_loss(
                case,
                actor,
                fx.value_model(),
                fx.imagination_env(),
                fx.actor_data(),
                estimator=(ValueEstimators.TDLambda, {}),
                imagination_horizon=3,
                use_reinforce=True,
            )
            losses["loss_actor"].backward()
            assert _squared_gradients(actor.parameters()) > 0

    def test_reinforce_return_normalization(self, case):
        value = fx.value_model()

        def fixed_statistics(loss):
            loss.return_low.fill_(-2.0)
            loss.return_high.fill_(8.0)
            loss.eval()

        with case.runs("reinforce_return_normalization"):
            loss, losses, imagined = run_actor_loss(
                case,
                fx.actor(log_prob=True),
                value,
                fx.imagination_env(),
                fx.actor_data(),
                estimator=(ValueEstimators.TDLambda, {}),
                before=fixed_statistics,
                imagination_horizon=3,
                discount_loss=False,
                entropy_bonus=0.0,
                use_reinforce=True,
            )
            baseline = value(imagined.select(*value.in_keys, strict=False))["state_value"]
            advantage = (imagined["lambda_target"] - baseline).detach()
            log_prob = _match_trailing_dim(imagined["action_log_prob"], imagined["lambda_target"])
            torch.testing.assert_close(losses["loss_actor"], -(log_prob * advantage / 10.0).mean())
            torch.testing.assert_close(losses["return_scale"], torch.tensor(10.0))
            # TorchRL compiles it with Inductor; the eager backend checks the same single graph.
            scale = torch.compile(loss._return_scale, fullgraph=True, backend="eager")
            torch.testing.assert_close(scale(imagined["lambda_target"]), torch.tensor(10.0))

    def test_return_statistics_checkpoint(self, case):
        with case.runs("return_statistics_checkpoint"):
            loss, losses, imagined = run_actor_loss(
                case,
                fx.actor(log_prob=True),
                fx.value_model(),
                fx.imagination_env(),
                fx.actor_data(),
                estimator=(ValueEstimators.TDLambda, {}),
                imagination_horizon=3,
                entropy_bonus=0.0,
                use_reinforce=True,
                return_normalization_rate=0.01,
            )
            low, high = torch.quantile(imagined["lambda_target"].detach(), torch.tensor([0.05, 0.95]))
            torch.testing.assert_close(loss.return_low, 0.01 * low)
            torch.testing.assert_close(loss.return_high, 0.01 * high)
            torch.testing.assert_close(losses["return_low"], loss.return_low)
            torch.testing.assert_close(losses["return_high"], loss.return_high)
            torch.testing.assert_close(losses["return_scale"], (loss.return_high - loss.return_low).clamp_min(1.0))
            checkpoint = {key: value.detach().clone() for key, value in loss.state_dict().items()}
            saved = (loss.return_low.clone(), loss.return_high.clone())
            loss.return_low.zero_()
            loss.return_high.zero_()
            loss.load_state_dict(checkpoint)
            torch.testing.assert_close((loss.return_low, loss.return_high), saved)
            loss.eval()
            loss(fx.actor_data())
            torch.testing.assert_close((loss.return_low, loss.return_high), saved)

    def test_value_loss_sync_gamma(self, case):
        value = fx.value_model()
        with case.runs("value_loss_sync_gamma"):
            actor_loss = case.build(fx.actor(), value, fx.imagination_env())
            actor_loss.make_value_estimator(ValueEstimators.TDLambda, gamma=0.95, lmbda=0.9)
            value_loss = DreamerV3ValueLoss(value, gamma=0.99)
            assert value_loss.gamma == 0.99
            value_loss.sync_gamma_with_actor_loss(actor_loss)
            assert value_loss.gamma == pytest.approx(0.95)

    def test_slow_critic_checkpoint_and_online_bootstrap(self, case):
        value = fx.value_model(bins=fx.SIZES.bins)
        with case.runs("slow_critic_checkpoint_and_online_bootstrap"):
            actor_loss = case.build(fx.actor(), value, fx.imagination_env())
            value_loss = DreamerV3ValueLoss(
                value,
                value_loss="two_hot",
                num_value_bins=fx.SIZES.bins,
                actor_loss=actor_loss,
                slow_critic_regularization=1.0,
            )
            SoftUpdate(value_loss, tau=0.02)
            online = tuple(value_loss.value_model_params.values(True, True))
            targets = tuple(value_loss.target_value_model_params.values(True, True))
            for parameter in actor_loss.__dict__["value_model"].parameters():
                assert any(parameter is p for p in online) and all(parameter is not p for p in targets)
            checkpoint = {key: value.detach().clone() for key, value in value_loss.state_dict().items()}
            assert any(key.startswith("target_value") for key in checkpoint)
            expected = [p.clone() for p in targets]
            with torch.no_grad():
                for parameter in targets:
                    parameter.add_(10.0)
            value_loss.load_state_dict(checkpoint)
            for actual, wanted in zip(value_loss.target_value_model_params.values(True, True), expected):
                torch.testing.assert_close(actual, wanted)


#: The learners of the stepper scenario: TorchRL's losses, or ours from ``with_torchrl_defaults``.
LEARNERS = {
    "torchrl": (DreamerV3ModelLoss, DreamerV3ActorLoss),
    "reconstruction-torchrl": (
        ReconstructionWorldModelLoss.with_torchrl_defaults,
        ImaginationActorLoss.with_torchrl_defaults,
    ),
    "barlow-torchrl": (BarlowTwinsWorldModelLoss.with_torchrl_defaults, ImaginationActorLoss.with_torchrl_defaults),
}


def _train(learner: str, stepper_class, steps: int = 3):
    """``(loss_module, metrics of each step)`` of ``steps`` updates of TorchRL's docstring learner."""
    loss_module, updater = fx.doc_learner(*LEARNERS[learner])
    optimizer = DreamerV3Optimizer(loss_module.parameters(), lr=1e-3, warmup_steps=0)
    stepper = stepper_class(loss_module, optimizer, updater, warmup_steps=1)
    stepper.warmup(fx.doc_sample())
    metrics = []
    for step in range(steps):
        torch.manual_seed(step)
        sample = fx.doc_sample(seed=step)
        metrics.append(stepper.step(None, sample))
        assert not sample["replay_context", "state"].requires_grad
    return loss_module, metrics


def _assert_same_training(ours, theirs) -> None:
    (module, metrics), (reference_module, reference_metrics) = ours, theirs
    for mine, reference in zip(metrics, reference_metrics):
        assert set(mine.keys()) == set(reference.keys())
        for key, value in reference.items():
            torch.testing.assert_close(mine[key], value, rtol=1e-5, atol=1e-6, msg=key)
    # Parameters, slow critic and return statistics (the two-hot bins have other names: docs/torchrl_script.md).
    state, reference_state = module.state_dict(), reference_module.state_dict()
    shared = set(state) & set(reference_state)
    assert {name for name in reference_state if name not in shared} <= {"model_loss.reward_bins"}
    for name in shared:
        torch.testing.assert_close(state[name], reference_state[name], rtol=1e-5, atol=1e-6, msg=name)


@pytest.mark.parametrize("learner", list(LEARNERS))
class TestStepperScenarios:
    """TorchRL's stepper docstring (TorchRL's test file has no stepper test) through ``DreamerV3Loss``."""

    @pytest.mark.parametrize("stepper_class", [DreamerV3OptimizationStepper, R2DreamerStepper])
    def test_docstring_example(self, learner, stepper_class):
        before = {name: p.detach().clone() for name, p in fx.doc_learner(*LEARNERS[learner])[0].named_parameters()}
        module, metrics = _train(learner, stepper_class, steps=1)
        assert any(not torch.equal(p, before[name]) for name, p in module.named_parameters())
        for key in ("loss_actor", "loss_value", "value_slow_loss", "loss_replay_value"):
            assert metrics[0][key].isfinite(), key

    def test_r2dreamer_stepper_updates_as_torchrl(self, learner):
        # mixed_precision=False: the same forward/backward, optimiser and slow-critic updates.
        _assert_same_training(_train(learner, R2DreamerStepper), _train(learner, DreamerV3OptimizationStepper))


def test_our_losses_train_as_torchrl():
    """With TorchRL's defaults, our model and actor losses (with TorchRL's value loss) update as TorchRL's."""
    ours = _train("reconstruction-torchrl", DreamerV3OptimizationStepper)
    _assert_same_training(ours, _train("torchrl", DreamerV3OptimizationStepper))
    # The Barlow Twins learner logs loss_model_barlow (and its diagnostics) in place of loss_model_reco.
    _, metrics = _train("barlow-torchrl", DreamerV3OptimizationStepper, steps=1)
    keys = (set(ours[1][0].keys()) - {"loss_model_reco"}) | {"loss_model_barlow", *DIAGNOSTICS} - {
        "kl_dynamic",
        "kl_representation",
    }
    assert set(metrics[0].keys()) == keys
