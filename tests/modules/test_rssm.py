"""Our RSSM modules: TorchRL's parameters, and every sampled latent from the configured estimator."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.modules import RSSMPosteriorV3, RSSMPriorV3, RSSMStateEstimatorV3

from torchrl_r2 import DreamerNets, R2DreamerConfig, make_agent, make_sample
from torchrl_r2.config import STRAIGHT_THROUGH_ESTIMATORS
from torchrl_r2.modules import R2RSSMPosterior, R2RSSMPrior, R2RSSMRollout
from torchrl_r2.modules.distributions import STRAIGHT_THROUGH

A, B, T = 2, 3, 5
PRIOR = dict(
    action_shape=(A,),
    action_dim=A,
    hidden_dim=16,
    rnn_hidden_dim=16,
    num_categoricals=4,
    num_classes=3,
    recurrent_model="block_gru",
    num_blocks=2,
    unimix=0.01,
)
POSTERIOR = dict(
    hidden_dim=16, num_categoricals=4, num_classes=3, rnn_hidden_dim=16, obs_embed_dim=6, use_rms_norm=True, unimix=0.01
)


def _nets(straight_through: str) -> DreamerNets:
    torch.manual_seed(0)
    return DreamerNets(R2DreamerConfig(size="tiny", straight_through=straight_through), action_dim=A)


def _expected(nets: DreamerNets, name: str, logits: torch.Tensor, seed: int) -> torch.Tensor:
    """The estimator applied to ``logits`` with the noise a module seeded with ``seed`` draws first."""
    torch.manual_seed(seed)
    noise = STRAIGHT_THROUGH[name].noise(logits.shape)
    return STRAIGHT_THROUGH[name].sample(logits, nets.config.unimix, noise).flatten(-2)


class TestModules:
    def test_same_parameters_as_torchrl(self):
        for ours, theirs in (
            (R2RSSMPrior(**PRIOR), RSSMPriorV3(**PRIOR)),
            (R2RSSMPosterior(**POSTERIOR), RSSMPosteriorV3(**POSTERIOR)),
        ):
            mine, torchrl = ours.state_dict(), theirs.state_dict()
            assert {k: v.shape for k, v in mine.items()} == {k: v.shape for k, v in torchrl.items()}
            ours.load_state_dict(torchrl)  # a TorchRL checkpoint loads as is

    def test_logits_and_belief_are_torchrl_s(self):
        ours, theirs = R2RSSMPrior(**PRIOR), RSSMPriorV3(**PRIOR)
        ours.load_state_dict(theirs.state_dict())
        state, belief, action = torch.zeros(B, 12), torch.randn(B, 16), torch.randn(B, A)
        logits, _, new_belief = ours(state, belief, action)
        # Same formulas, float32 rounding apart: the gated sum is one lerp, and the gates are read
        # as views, so a few entries take the vectorised exp where TorchRL's take the scalar one.
        torch.testing.assert_close(logits, theirs(state, belief, action)[0], rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(new_belief, theirs(state, belief, action)[2], rtol=1e-5, atol=1e-6)

    @pytest.mark.parametrize("name", STRAIGHT_THROUGH_ESTIMATORS)
    def test_prior_samples_with_its_estimator(self, name):
        # The prior's forward is the imagination step (ImaginationActorLoss, DreamerEnv).
        nets = _nets(name)
        state, belief = torch.zeros(B, nets.state_dim), torch.randn(B, nets.belief_dim)
        action = torch.randn(B, A)
        torch.manual_seed(1)
        logits, sample, _ = nets.prior(state, belief, action)
        assert torch.equal(sample, _expected(nets, name, logits, seed=1))

    @pytest.mark.parametrize("name", STRAIGHT_THROUGH_ESTIMATORS)
    def test_acting_samples_with_the_estimator(self, name):
        nets = _nets(name)
        estimator = nets.acting_policy()[1]
        assert isinstance(estimator, RSSMStateEstimatorV3) and estimator.posterior is nets.posterior
        td = TensorDict(
            {
                "state": torch.zeros(B, nets.state_dim),
                "belief": torch.randn(B, nets.belief_dim),
                "previous_action": torch.randn(B, A),
                "encoded_latents": torch.randn(B, nets.embed_dim),
                "is_init": torch.tensor([[True], [False], [False]]),
            },
            [B],
        )
        torch.manual_seed(2)
        with torch.no_grad():
            out = estimator(td.clone())
            logits, _ = nets.posterior(out["belief"], td["encoded_latents"])
        assert torch.equal(out["state"], _expected(nets, name, logits, seed=2))

    @pytest.mark.parametrize("name", STRAIGHT_THROUGH_ESTIMATORS)
    def test_rollout_samples_the_posterior_with_the_estimator(self, name):
        nets = _nets(name)
        rollout = nets.world_model()[1]
        assert isinstance(rollout, R2RSSMRollout) and rollout._fast_path
        sample = nets.world_model()[0](make_sample(nets.config, A, batch=B, length=T))
        torch.manual_seed(3)
        out = rollout(sample)
        # (T, B, S, K): the noise of every step is drawn first, then step t uses noise[t]
        logits = out["next", "posterior_logits"].transpose(0, 1)
        assert torch.equal(out["next", "state"].transpose(0, 1), _expected(nets, name, logits, seed=3))
        # The state fed to step t+1 is the sample of step t (no reset in make_sample after t = 0).
        assert torch.equal(out["state"][:, 1:], out["next", "state"][:, :-1])

    # The scan's backward health probe (hoptorch) runs torch code that warns about torch.jit.
    @pytest.mark.filterwarnings("ignore:`torch.jit.script_method` is deprecated:DeprecationWarning")
    @pytest.mark.parametrize("name", STRAIGHT_THROUGH_ESTIMATORS)
    def test_scan_backend_matches_the_loop(self, name):
        nets = _nets(name)
        rollout = nets.world_model()[1]
        sample = nets.world_model()[0](make_sample(nets.config, A, batch=B, length=T)).detach()
        torch.manual_seed(4)
        loop = rollout(sample.clone())
        rollout.compile_rollout("scan", unroll=2, compile=False)  # T = 5: one padded step
        torch.manual_seed(4)
        scan = rollout(sample.clone())
        assert torch.equal(loop["next", "state"], scan["next", "state"])
        for key in (("next", "posterior_logits"), ("next", "prior_logits"), ("next", "belief")):
            torch.testing.assert_close(loop[key], scan[key], rtol=1e-5, atol=1e-5)
        scan["next", "posterior_logits"].sum().backward()
        assert all(p.grad is not None for p in nets.posterior.parameters())

    def test_gumbel_gradient_reaches_the_posterior_through_the_state(self):
        nets = _nets("gumbel")
        world_model = nets.world_model()
        out = world_model(make_sample(nets.config, A, batch=B, length=T))
        out["next", "state"].mul(torch.randn_like(out["next", "state"])).sum().backward()
        assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in nets.posterior.parameters())

    def test_unknown_estimator(self):
        message = r"straight_through='st' is unknown; choose one of \('gumbel', 'probs'\)"
        with pytest.raises(ValueError, match=message):
            R2RSSMPosterior(**POSTERIOR, straight_through="st")
        with pytest.raises(ValueError, match=r"straight_through='st' is unknown"):
            R2DreamerConfig(straight_through="st")


@pytest.mark.parametrize("name", STRAIGHT_THROUGH_ESTIMATORS)
def test_agent_wires_one_estimator_everywhere(name):
    agent = make_agent(R2DreamerConfig(size="tiny", imagination_horizon=2, straight_through=name), A)
    transition = agent.imagination_env.world_model.get_transition_model_operator().module
    assert transition is agent.nets.prior
    assert (agent.nets.prior.straight_through, agent.nets.posterior.straight_through) == (name, name)
    assert agent.nets.prior.unimix == agent.nets.posterior.unimix == 0.01
