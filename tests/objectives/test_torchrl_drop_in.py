"""Our world-model losses in place of TorchRL's ``DreamerV3ModelLoss``: its arguments, keys and shapes.

Both losses run over one world model wired as TorchRL's script wires it
(``tests/dreamer_v3_parts.py``: encoder, RSSM rollout, decoder, projector, reward and
continue heads) on the same sample with the same noise, so every term they share
must agree to float32 noise.
"""

from __future__ import annotations

import inspect

import pytest
import torch
import torchrl_dreamer_v3_fixtures as fx
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.objectives import DreamerV3ModelLoss

import dreamer_v3_parts as parts
from torchrl_r2.objectives import BarlowTwinsWorldModelLoss, ReconstructionWorldModelLoss
from torchrl_r2.objectives.decoder_free import DecoderFreeWorldModelLoss
from torchrl_r2.settings import WorldModelWeights

OBS, ACT = 3, 1
#: What TorchRL's script passes to DreamerV3ModelLoss (its continuation horizon 333).
SCRIPT = dict(
    num_reward_bins=parts.SIZES.bins,
    free_bits=1.0,
    kl_mode="separate",
    lambda_dynamic=0.5,
    lambda_representation=0.1,
    unimix=0.01,
    lambda_continue=1.0,
    continue_target_scale=1 - 1 / 333,
    global_average=False,
)
SHARED = ("loss_model_reward", "loss_model_continue", "loss_model_dynamic", "loss_model_representation")


def _world_model(seed: int = 0):
    torch.manual_seed(seed)
    return parts.world_model(parts.nets(OBS, ACT), decoder=True, projector=True)


def _both(ours_class, ours_settings: dict, theirs_settings: dict | None = None, world_model=None, sample=None):
    """``(ours, theirs)`` outputs: ``((losses, posterior), (losses, posterior))`` with the same noise."""
    world_model = world_model or _world_model()
    sample = parts.sample(OBS, ACT) if sample is None else sample
    ours = ours_class(world_model, **ours_settings)
    theirs = DreamerV3ModelLoss(world_model, **(ours_settings if theirs_settings is None else theirs_settings))
    results = []
    for loss in (ours, theirs):
        loss.set_keys(pixels="observation")
        torch.manual_seed(7)  # the posterior's samples
        results.append(loss(sample))
    return results


def _assert_terms_equal(mine, reference, keys) -> None:
    for key in keys:
        assert mine[key].shape == reference[key].shape == (1,), key
        torch.testing.assert_close(mine[key], reference[key], rtol=1e-5, atol=1e-6, msg=key)


class TestDreamerV3ModelLossArguments:
    def test_every_torchrl_argument_is_accepted(self):
        torchrl = set(inspect.signature(DreamerV3ModelLoss).parameters) - {"world_model"}
        ours = {
            *inspect.signature(DecoderFreeWorldModelLoss).parameters,
            *inspect.signature(ReconstructionWorldModelLoss).parameters,
            *WorldModelWeights.__dataclass_fields__,
            *WorldModelWeights.TORCHRL_NAMES,
        }
        assert torchrl <= ours, sorted(torchrl - ours)
        defaults = {
            name: p.default
            for name, p in inspect.signature(DreamerV3ModelLoss).parameters.items()
            if name != "world_model"
        }
        ReconstructionWorldModelLoss(_world_model(), **defaults)  # all of them at once, TorchRL's defaults

    @pytest.mark.parametrize(
        "settings",
        [
            SCRIPT,
            {**SCRIPT, "lambda_kl": 2.0, "free_bits": 0.0, "lambda_reward": 0.7, "detach_output": True},
            {**SCRIPT, "reward_two_hot": False},
            {
                **SCRIPT,
                "kl_mode": "balanced",
                "kl_alpha": 0.7,
                "lambda_kl": 1.5,
                "free_bits": 0.0,
                "lambda_dynamic": 1.0,
                "lambda_representation": 0.1,
                "unimix": 0.0,
            },
        ],
        ids=["script", "weights", "scalar-reward", "balanced"],
    )
    def test_shared_terms_equal_torchrl(self, settings):
        (mine, posterior), (reference, theirs) = _both(BarlowTwinsWorldModelLoss, settings)
        shared = [key for key in reference.keys() if key != "loss_model_reco"]
        assert set(shared) <= set(mine.keys())
        _assert_terms_equal(mine, reference, shared)
        for key in [("next", "state"), ("next", "belief"), ("next", "true_reward"), ("next", "reward")]:
            torch.testing.assert_close(posterior[key], theirs[key], msg=str(key))
        assert mine["loss_model_barlow"].shape == (1,)

    def test_shared_gradients_equal_torchrl(self):
        world_model = _world_model()
        # free_bits=0: the KL terms pass gradients too
        settings = {**SCRIPT, "free_bits": 0.0}
        (mine, _), (reference, _) = _both(BarlowTwinsWorldModelLoss, settings, world_model=world_model)
        params = [p for p in world_model.parameters() if p.requires_grad]
        ours = torch.autograd.grad(sum(mine[k] for k in SHARED).sum(), params, allow_unused=True)
        theirs = torch.autograd.grad(sum(reference[k] for k in SHARED).sum(), params, allow_unused=True)
        assert sum(g is not None for g in ours) > 10
        for a, b in zip(ours, theirs):
            assert (a is None) == (b is None)
            if a is not None:
                torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)

    @pytest.mark.parametrize(
        "settings",
        [
            {"reco_symlog": True},
            {"reco_symlog": False, "reco_loss": "l1", "lambda_reco": 0.5},
            {"reco_symlog": True, "global_average": True},
        ],
        ids=["symlog", "l1", "global-average"],
    )
    def test_reconstruction_equals_torchrl(self, settings):
        (mine, _), (reference, _) = _both(ReconstructionWorldModelLoss, {**SCRIPT, **settings})
        _assert_terms_equal(mine, reference, ["loss_model_reco", *SHARED])

    def test_reconstruction_of_several_observations_equals_torchrl(self):
        world_model, sample = _world_model(), parts.sample(OBS, ACT)
        settings = {**SCRIPT, "reco_symlog": [True, False]}
        losses = []
        for loss_class in (ReconstructionWorldModelLoss, DreamerV3ModelLoss):
            loss = loss_class(world_model, **settings)
            loss.set_keys(pixels=["observation", "observation"], reco_pixels=["reco_pixels", "reco_symlog"])
            torch.manual_seed(7)
            losses.append(loss(sample)[0])
        _assert_terms_equal(*losses, ["loss_model_reco"])

    def test_zero_continue_weight_keeps_its_entry(self):
        (mine, _), (reference, _) = _both(BarlowTwinsWorldModelLoss, {**SCRIPT, "lambda_continue": 0.0})
        assert "loss_model_continue" not in reference.keys()
        assert mine["loss_model_continue"].item() == 0.0

    @pytest.mark.parametrize(
        "settings", [{"lambda_reco": 1.0}, {"reco_loss": "l2"}, {"reco_symlog": True}, {"global_average": True}]
    )
    def test_reconstruction_settings_without_a_decoder_raise(self, settings):
        name = next(iter(settings))
        with pytest.raises(ValueError, match=rf"{name}=.* reconstruction term .* has no decoder .* loss_model_barlow"):
            BarlowTwinsWorldModelLoss(_world_model(), **settings)

    @pytest.mark.parametrize(
        "settings, message",
        [
            ({"kl_alpha": 0.8}, "kl_alpha weighs TorchRL's balanced KL; pass kl_mode='balanced'"),
            ({"kl_mode": "balanced", "lambda_dynamic": 0.5}, r"lambda_dynamic=0.5 would be ignored"),
            ({"kl_mode": "balanced", "unimix": 0.01}, r"unimix=0.01 would be ignored"),
            ({"kl_mode": "mixed"}, r"kl_mode must be one of \['balanced', 'separate'\], got 'mixed'"),
            ({"continue_target_scale": 0.0}, "continue_target_scale must be > 0, got 0.0"),
            ({"continue_target_scale": 1.5}, "continue_target_scale must be <= 1, got 1.5"),
        ],
    )
    def test_settings_that_would_be_ignored_or_are_out_of_range_raise(self, settings, message):
        with pytest.raises(ValueError, match=message):
            BarlowTwinsWorldModelLoss(_world_model(), **settings)

    def test_lambda_kl_is_a_schedulable_buffer(self):
        loss = BarlowTwinsWorldModelLoss(_world_model(), **{**SCRIPT, "free_bits": 0.0})
        loss.set_keys(pixels="observation")
        sample = parts.sample(OBS, ACT)
        torch.manual_seed(7)
        before, _ = loss(sample)
        loss.lambda_kl = 2.0
        torch.manual_seed(7)
        after, _ = loss(sample)
        assert "lambda_kl" in dict(loss.named_buffers())
        for key in ("loss_model_dynamic", "loss_model_representation"):
            torch.testing.assert_close(after[key], 2 * before[key])

    @pytest.mark.parametrize(
        "settings, error, message",
        [
            ({"lambda_reco": 0.5, "lambda_reconstruction": 0.5}, ValueError, "give one"),
            ({"reco_symlog": True, "symlog_target": True}, ValueError, "not both"),
            ({"reco_loss": "huber"}, ValueError, "reco_loss must be 'l1' or 'l2', got 'huber'"),
            ({"reco_symlog": [True, 1]}, TypeError, "reco_symlog must be a bool or a list of bools"),
            ({"lambda_reco": -1.0}, ValueError, "lambda_reco must be >= 0"),
        ],
    )
    def test_bad_reconstruction_settings(self, settings, error, message):
        with pytest.raises(error, match=message):
            ReconstructionWorldModelLoss(_world_model(), **settings)


class TestDreamerV3ModelLossKeys:
    def test_torchrl_key_names(self):
        world_model = _world_model()
        loss = BarlowTwinsWorldModelLoss(world_model, **SCRIPT)
        loss.set_keys(pixels="observation", true_reward="sample_reward", done="finished")
        sample = parts.sample(OBS, ACT)
        torch.manual_seed(7)
        losses, posterior = loss(sample)
        torch.testing.assert_close(posterior["next", "sample_reward"], sample["next", "reward"])
        # Without ``terminated`` the flag is read from ``done`` (TorchRL's fallback).
        fallback = sample.clone()
        fallback["next", "finished"] = fallback["next"].pop("terminated")
        torch.manual_seed(7)
        other, _ = loss(fallback)
        torch.testing.assert_close(other["loss_model_continue"], losses["loss_model_continue"])
        assert ("next", "finished") in loss.in_keys

    def test_decoder_key_without_a_decoder_raises_why(self):
        with pytest.raises(
            ValueError,
            match=r"^BarlowTwinsWorldModelLoss.set_keys: 'reco_pixels' names the "
            r"decoder's output, and this loss has no decoder",
        ):
            BarlowTwinsWorldModelLoss(_world_model()).set_keys(reco_pixels="x")

    def test_unknown_key_gets_one_line(self):
        with pytest.raises(ValueError) as error:
            ReconstructionWorldModelLoss(_world_model()).set_keys(reco="x")
        assert str(error.value) == (
            "ReconstructionWorldModelLoss.set_keys: unknown key 'reco'; the accepted keys are pixels, reward, "
            "true_reward, terminated, done, encoded_latents, projection, prior_logits, posterior_logits, "
            "reward_logits, continue_pred, reco_pixels."
        )


def _stub_losses(loss_class, world_model=None, data=None, **settings):
    """``(losses, output)`` of ``loss_class`` over the plain-module stub of TorchRL's tests."""
    loss = loss_class(world_model or fx.stub_world_model(), num_reward_bins=fx.SIZES.bins, **settings)
    return loss, *loss(fx.world_model_data() if data is None else data)


class TestTorchRLWorldModels:
    """What TorchRL's own tests and docstrings hand a DreamerV3 model loss."""

    def test_plain_module_without_in_keys(self):
        loss, losses, output = _stub_losses(ReconstructionWorldModelLoss, lambda_continue=0.0)
        assert losses["loss_model_reco"].shape == (1,) and ("next", "reco_pixels") in output.keys(True)
        # Only what the loss itself reads: the world model's inputs are not known.
        assert loss.in_keys == [("next", "pixels"), ("next", "reward")]

    def test_plain_module_without_a_continue_head_is_named(self):
        # The authors' lambda_continue=1.0 trains a continue head; TorchRL's loss would skip the term.
        with pytest.raises(KeyError, match=r"continue_pred\W+ is missing; it should be written by the world model"):
            _stub_losses(BarlowTwinsWorldModelLoss)

    @pytest.mark.parametrize("entry", [True, False])
    def test_continue_term_off_reads_nothing(self, entry):
        data = fx.world_model_data()
        del data["next", "terminated"], data["next", "done"]
        loss, losses, _ = _stub_losses(
            BarlowTwinsWorldModelLoss, data=data, lambda_continue=0.0, continue_entry_when_off=entry
        )
        assert ("loss_model_continue" in losses.keys()) is entry == ("loss_model_continue" in loss.out_keys)
        if entry:
            assert losses["loss_model_continue"].item() == 0.0
        assert not {("next", "terminated"), ("next", "done")} & set(loss.in_keys)

    def test_continue_entry_when_off_must_be_a_bool(self):
        with pytest.raises(TypeError, match="continue_entry_when_off must be a bool, got 0"):
            BarlowTwinsWorldModelLoss(None, continue_entry_when_off=0)

    def test_world_model_reading_true_reward(self):
        # The inputs are checked after the loss moves the reward to true_reward, where the world model reads it.
        copy = TensorDictModule(torch.clone, in_keys=[("next", "true_reward")], out_keys=[("next", "copied")])
        world_model = TensorDictSequential(_world_model(), copy)
        assert ("next", "true_reward") in world_model.in_keys
        loss = BarlowTwinsWorldModelLoss(world_model, **SCRIPT)
        loss.set_keys(pixels="observation")
        sample = parts.sample(OBS, ACT)
        _, output = loss(sample)
        torch.testing.assert_close(output["next", "copied"], sample["next", "reward"])
        with pytest.raises(KeyError, match="entry 'action' is missing"):
            loss(sample.exclude("action"))

    def test_deprecated_reward_logits_layout_warns_and_reads_them(self):
        torch.manual_seed(0)
        world_model = fx.stub_world_model()
        data = fx.world_model_data()
        _, expected, _ = _stub_losses(
            BarlowTwinsWorldModelLoss, world_model=world_model, data=data, lambda_continue=0.0
        )
        with pytest.warns(DeprecationWarning, match=r"reward logits at \('next', 'reward'\).*removed in v0.16"):
            _, losses, _ = _stub_losses(
                BarlowTwinsWorldModelLoss,
                world_model=fx.LegacyRewardLogits(world_model),
                data=data,
                lambda_continue=0.0,
            )
        torch.testing.assert_close(losses["loss_model_reward"], expected["loss_model_reward"])

    def test_reward_logits_missing_in_both_places(self):
        class NoReward(torch.nn.Module):
            def forward(self, tensordict):
                tensordict = world_model(tensordict)
                del tensordict["next", "reward_logits"], tensordict["next", "reward"]
                return tensordict

        world_model = fx.stub_world_model()
        with pytest.raises(KeyError, match=r"reward_logits\W+ is missing; it should be written by the world model"):
            _stub_losses(BarlowTwinsWorldModelLoss, world_model=NoReward(), lambda_continue=0.0)


class TestTorchRLDefaults:
    @pytest.mark.parametrize("loss_class", [BarlowTwinsWorldModelLoss, ReconstructionWorldModelLoss])
    def test_one_step_gives_torchrl_defaults(self, loss_class):
        loss = loss_class.with_torchrl_defaults(None, kl_alpha=0.7)
        settings = (loss.kl_mode, loss.kl_alpha, float(loss.lambda_continue), loss.detach_output)
        assert settings == ("balanced", 0.7, 0.0, True)
        assert not loss.continue_entry_when_off
        assert getattr(loss, "reco_symlog", True) is True
        # Arguments given win, as in TorchRL's constructor.
        assert loss_class.with_torchrl_defaults(None, detach_output=False).detach_output is False

    def test_defaults_equal_torchrl_on_the_script_world_model(self):
        world_model, sample = _world_model(), parts.sample(OBS, ACT)
        results = []
        bins = {"num_reward_bins": parts.SIZES.bins}
        for loss in (
            ReconstructionWorldModelLoss.with_torchrl_defaults(world_model, **bins),
            DreamerV3ModelLoss(world_model, **bins),
        ):
            loss.set_keys(pixels="observation")
            torch.manual_seed(7)
            results.append(loss(sample))
        (mine, posterior), (reference, theirs) = results
        assert set(mine.keys()) == set(reference.keys()) == {"loss_model_reco", "loss_model_reward", "loss_model_kl"}
        _assert_terms_equal(mine, reference, reference.keys())
        assert not posterior["next", "state"].requires_grad and not theirs["next", "state"].requires_grad

    def test_authors_defaults_differ_as_documented(self):
        # The input of TorchRL's "sums only event dims" scenario: a float vector of ones, reconstructed as zeros.
        target = torch.ones(fx.B, fx.T, 4)
        logits = torch.zeros(fx.B, fx.T, fx.SIZES.categoricals, fx.SIZES.classes)
        data = TensorDict(
            {
                "next": {
                    "pixels": target,
                    "reco_pixels": torch.zeros_like(target),
                    "prior_logits": logits,
                    "posterior_logits": logits,
                    "reward": torch.zeros(fx.B, fx.T, 1),
                }
            },
            [fx.B, fx.T],
        )
        world_model = TensorDictModule(
            torch.zeros_like, in_keys=[("next", "true_reward")], out_keys=[("next", "reward")]
        )
        settings = dict(reward_two_hot=False, free_bits=0.0, lambda_continue=0.0)
        ours, _ = ReconstructionWorldModelLoss(world_model, **settings)(data)
        torchrl_defaults, _ = ReconstructionWorldModelLoss.with_torchrl_defaults(world_model, **settings)(data)
        theirs, _ = DreamerV3ModelLoss(world_model, **settings)(data)
        # The authors' rule compares the observation as it is: 4 x 1^2; TorchRL's symlogs both: 4 x symlog(1)^2.
        assert ours["loss_model_reco"].item() == pytest.approx(4.0)
        assert theirs["loss_model_reco"].item() == pytest.approx(1.9218, abs=1e-4)
        torch.testing.assert_close(torchrl_defaults["loss_model_reco"], theirs["loss_model_reco"])
        # The authors' KL is the paper's two terms: no loss_model_kl.
        assert {"loss_model_dynamic", "loss_model_representation"} <= set(ours.keys())
        assert "loss_model_kl" not in ours.keys() and "loss_model_kl" in torchrl_defaults.keys()
