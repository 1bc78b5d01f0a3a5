"""The Dreamer baseline's world-model loss: reconstruction from the reference's formula, shared terms."""

from __future__ import annotations

import pytest
import torch
from torchrl.objectives import DreamerV3ModelLoss

from torchrl_r2 import R2DreamerConfig, make_sample, make_world_model
from torchrl_r2.objectives import ReconstructionWorldModelLoss
from torchrl_r2.objectives.reconstruction import reconstruction_loss


def _symlog64(x: torch.Tensor) -> torch.Tensor:
    return torch.sign(x) * torch.log1p(x.abs())


class TestReconstructionLoss:
    def test_images_from_the_formula(self):
        generator = torch.Generator().manual_seed(0)
        target = torch.randint(0, 256, (2, 3, 3, 8, 8), dtype=torch.uint8, generator=generator)
        prediction = torch.rand(2, 3, 3, 8, 8, generator=generator)
        # sum over C, H, W of (x_hat - x / 255)^2, mean over B * T
        expected = (prediction.double() - target.double() / 255).pow(2).sum((2, 3, 4)).mean()
        torch.testing.assert_close(reconstruction_loss(prediction, target).double(), expected, rtol=1e-6, atol=0)

    def test_vectors_compare_the_prediction_with_symlog_of_the_target(self):
        generator = torch.Generator().manual_seed(1)
        target = torch.randn(4, 5, 6, generator=generator) * 10
        prediction = torch.randn(4, 5, 6, generator=generator).requires_grad_()
        with torch.no_grad():  # one entry within 1e-4 of its target: a squared error below the 1e-8 floor
            prediction[0, 0, 0] = _symlog64(target[0, 0, 0]) + 5e-5
        loss = reconstruction_loss(prediction, target, symlog_target=True)
        error = (prediction.detach().double() - _symlog64(target.double())).pow(2)
        error[0, 0, 0] = 0.0
        torch.testing.assert_close(loss.double(), error.sum(-1).mean(), rtol=1e-6, atol=0)
        loss.backward()
        assert prediction.grad[0, 0, 0] == 0 and (prediction.grad[0, 0, 1:] != 0).all()

    def test_shapes_must_match(self):
        with pytest.raises(ValueError, match=r"prediction \(2, 3\) and target \(2, 4\)"):
            reconstruction_loss(torch.zeros(2, 3), torch.zeros(2, 4))


class TestReconstructionWorldModelLoss:
    def test_matches_torchrl_dreamer_v3_model_loss_on_images(self):
        # Where TorchRL's loss computes the reference's maths (images; a KL with a mixture, so that its
        # log(softmax) is finite), every term agrees: the shared terms are the same functions.
        config = R2DreamerConfig(size="tiny", method="dreamer", kl_unimix=0.01)
        torch.manual_seed(0)
        world_model = make_world_model(config, action_dim=2)
        sample = make_sample(config, 2, batch=2, length=5, generator=torch.Generator().manual_seed(1))
        ours = ReconstructionWorldModelLoss(world_model, unimix=0.01)
        theirs = DreamerV3ModelLoss(
            world_model,
            kl_mode="separate",
            unimix=0.01,
            reco_loss="l2",
            reco_symlog=False,
            lambda_continue=1.0,
            reward_two_hot=True,
            global_average=False,
            detach_output=False,
        )
        torch.manual_seed(2)
        mine, _ = ours(sample)
        torch.manual_seed(2)
        reference, _ = theirs(sample)
        for name in ("reco", "reward", "continue", "dynamic", "representation"):
            key = f"loss_model_{name}"
            torch.testing.assert_close(mine[key], reference[key], rtol=1e-5, atol=1e-6, msg=key)

    def test_raw_logit_kl_stays_finite_where_torchrl_gives_nan(self):
        config = R2DreamerConfig(size="tiny", method="dreamer", unimix=0.0)
        torch.manual_seed(0)
        world_model = make_world_model(config, action_dim=2)
        posterior = world_model[1].rssm_posterior.module.obs_rnn_to_post_projector[-1]
        with torch.no_grad():  # class 0 leads by 200: the other probabilities underflow in float32
            posterior.bias.view(config.model.stoch, config.model.classes)[:, 0] += 200.0
        sample = make_sample(config, 2, batch=2, length=3)
        losses, _ = ReconstructionWorldModelLoss(world_model)(sample)
        assert all(torch.isfinite(losses[k]) for k in losses.keys() if k.startswith("loss_"))
        theirs = DreamerV3ModelLoss(world_model, kl_mode="separate", unimix=0.0, reco_symlog=False)
        reference, _ = theirs(sample)
        assert torch.isnan(reference["loss_model_representation"]).any()

    def test_gradient_reaches_the_decoder_rssm_and_encoder(self):
        config = R2DreamerConfig(size="tiny", method="dreamer")
        world_model = make_world_model(config, action_dim=2)
        losses, _ = ReconstructionWorldModelLoss(world_model)(make_sample(config, 2, batch=2, length=3))
        losses["loss_model_reco"].backward()
        decoder, encoder = world_model[2].module, world_model[0].module
        posterior = world_model[1].rssm_posterior.module
        for module in (decoder, encoder, posterior):
            assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in module.parameters())

    def test_vector_observations(self):
        config = R2DreamerConfig(size="tiny", method="dreamer")
        world_model = make_world_model(config, action_dim=2, observation_shape=(5,))
        loss = ReconstructionWorldModelLoss(world_model, symlog_target=True)
        loss.set_keys(pixels="observation")
        losses, posterior = loss(make_sample(config, 2, batch=2, length=3, observation_shape=(5,)))
        expected = reconstruction_loss(
            posterior["next", "reco_pixels"], posterior["next", "observation"], symlog_target=True
        )
        torch.testing.assert_close(losses["loss_model_reco"], expected.reshape(1))

    def test_bad_weight(self):
        config = R2DreamerConfig(size="tiny", method="dreamer")
        with pytest.raises(ValueError, match="lambda_reconstruction"):
            ReconstructionWorldModelLoss(make_world_model(config, action_dim=2), lambda_reconstruction=-1.0)

    def test_keys(self):
        config = R2DreamerConfig(size="tiny", method="dreamer")
        loss = ReconstructionWorldModelLoss(make_world_model(config, action_dim=2))
        loss.set_keys(reco_pixels="decoded")
        assert loss.tensor_keys.reco_pixels == "decoded" and loss.tensor_keys.reward == "reward"
        with pytest.raises(
            KeyError, match=r"\('next', 'decoded'\) is missing; it should be written by the world model's decoder"
        ):
            loss(make_sample(config, 2, batch=2, length=3))
