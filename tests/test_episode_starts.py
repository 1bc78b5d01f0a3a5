"""Episode starts and ends in training, checked against acting and against the reference's formulas.

- Training sees what acting sees: over an episode start, the learner's RSSM rollout on
  replay frame rows gives the acting policy's posterior on the same frames.
- A slice that crosses an episode boundary gives, after the reset, the posterior of a
  slice that starts there.
- The replay critic at a boundary: lambda-returns cut at ``is_last``, weights
  ``1 - is_last`` (the authors' ``dreamer.py``: ``_lambda_return`` and the replay critic
  loss in ``_cal_grad``).

The categorical samples are made deterministic (unimix 0 and posterior logits whose class
0 leads by more than the whole range of the sampling noise), so that two computations can
be compared exactly whatever the straight-through estimator.
"""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import DreamerV3ValueLoss, SoftUpdate

from torchrl_r2 import DreamerNets, R2DreamerConfig
from torchrl_r2.training.frames import TRAJ_KEY, FrameStream, learner_batch

A, OBS = 2, 5  # action size, observation size
EPISODES = (7, 9)  # agent steps of the two episodes
LEAD = 50.0  # logit lead of class 0: beyond the +-20 range of Gumbel noise in float32


@pytest.fixture(scope="module")
def nets() -> DreamerNets:
    torch.manual_seed(0)
    nets = DreamerNets(R2DreamerConfig(size="tiny", unimix=0.0), action_dim=A, observation_shape=(OBS,))
    last = nets.posterior.obs_rnn_to_post_projector[-1]
    size = nets.config.model
    with torch.no_grad():
        last.weight.mul_(0.3)  # logits still depend on belief and frame, by O(1)
        last.bias.view(size.stoch, size.classes)[:, 0] += LEAD
    return nets


def _act(nets: DreamerNets) -> TensorDict:
    """Run the acting policy over two episodes; return the collector's ``[1, steps]`` transitions."""
    generator = torch.Generator().manual_seed(1)
    policy = nets.acting_policy()
    state, belief = torch.zeros(1, nets.state_dim), torch.zeros(1, nets.belief_dim)
    previous = torch.zeros(1, A)
    steps = []
    for episode, length in enumerate(EPISODES):
        frames = torch.randn(length + 1, 1, OBS, generator=generator)
        for t in range(length):
            td = TensorDict(
                {
                    "observation": frames[t],
                    "state": state,
                    "belief": belief,
                    "previous_action": previous,
                    "is_init": torch.tensor([[t == 0]]),
                },
                [1],
            )
            with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
                td = policy(td)
            state, belief, previous = td["state"], td["belief"], td["action"]
            last = t == length - 1
            steps.append(
                TensorDict(
                    {
                        "observation": frames[t],
                        "action": td["action"],
                        "state": state,
                        "belief": belief,
                        "is_init": torch.tensor([[t == 0]]),
                        TRAJ_KEY: torch.tensor([episode]),
                        "next": {
                            "observation": frames[t + 1],
                            "reward": torch.randn(1, 1, generator=generator),
                            "done": torch.tensor([[last]]),
                            "terminated": torch.tensor([[False]]),
                            "truncated": torch.tensor([[last]]),
                        },
                    },
                    [1],
                )
            )
    return torch.stack(steps, 1)


def _frames(nets: DreamerNets) -> TensorDict:
    stream = FrameStream(1, "observation")
    return stream(_act(nets))


def _posterior(nets: DreamerNets, rows: TensorDict, episode_starts: str = "encode") -> TensorDict:
    with torch.no_grad():
        return nets.world_model()(learner_batch(rows.unsqueeze(0), "observation", episode_starts))[0]


def test_training_rollout_gives_the_acting_posterior_over_an_episode_start(nets):
    rows = _frames(nets)
    first = int(rows["is_first"].squeeze(-1).nonzero()[1])  # the second episode's first frame
    assert rows["done"][first - 1] and first == EPISODES[0] + 1
    out = _posterior(nets, rows)
    # Training row t encodes frame t + 1; acting stored its posterior with that frame (not on last frames).
    acted = ~rows["done"].squeeze(-1)[1:]
    belief, state = rows["belief"][1:], rows["state"][1:]
    torch.testing.assert_close(out["next", "belief"][acted], belief[acted])
    torch.testing.assert_close(out["next", "state"][acted], state[acted])
    # The acting posterior's logits on the same beliefs and frames.
    with torch.no_grad():
        embedding = nets.encoder(rows["observation"][1:])
        logits, _ = nets.posterior(belief, embedding)
    torch.testing.assert_close(out["next", "posterior_logits"][acted], logits[acted])
    # The first frame is encoded from a zero state: its belief is the same in both episodes.
    torch.testing.assert_close(out["next", "belief"][first - 1], rows["belief"][0])


def test_torchrl_convention_differs_after_an_episode_start(nets):
    rows = _frames(nets)
    first = EPISODES[0] + 1
    ours, torchrl = _posterior(nets, rows), _posterior(nets, rows, "torchrl")
    # TorchRL restarts on the step out of the first frame: the frame after it loses the first frame's
    # latent and action, and its belief is no longer the acting one.
    acting = rows["belief"][first + 1]
    torch.testing.assert_close(ours["next", "belief"][first], acting)
    gap = (torchrl["next", "belief"][first] - acting).abs().mean()
    assert gap > 1e-2, gap


def test_a_slice_across_a_boundary_restarts_like_a_slice_that_starts_there(nets):
    rows = _frames(nets)
    first = EPISODES[0] + 1
    across = _posterior(nets, rows[first - 4 :])
    starting = _posterior(nets, rows[first - 1 :])  # context: the previous episode's last frame
    for key in ("belief", "state", "posterior_logits", "prior_logits"):
        torch.testing.assert_close(across["next", key][3:], starting["next", key], msg=key)
    assert across["is_init"][3] and not across["is_init"][:3].any()


def _two_hot_nll(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """-log p(target) of 255 symexp bins with linear interpolation between neighbours (float64)."""
    grid = torch.linspace(-20, 20, 255, dtype=torch.float64)
    bins = torch.sign(grid) * (torch.exp(grid.abs()) - 1)
    target = target.double().clamp(bins[0], bins[-1])
    upper = torch.searchsorted(bins, target).clamp(1, 254)
    lower = upper - 1
    weight = (target - bins[lower]) / (bins[upper] - bins[lower])
    log_probs = logits.double().log_softmax(-1)
    return -(1 - weight) * log_probs.gather(-1, lower.unsqueeze(-1)).squeeze(-1) - weight * log_probs.gather(
        -1, upper.unsqueeze(-1)
    ).squeeze(-1)


def test_replay_critic_at_a_boundary_follows_the_reference(nets):
    rows = _frames(nets)
    first = EPISODES[0] + 1
    window = rows[first - 5 : first + 4]  # last frame at position 4 of the slice, first frame at 5
    batch = learner_batch(window.unsqueeze(0), "observation")[0]
    T = batch.shape[0]
    generator = torch.Generator().manual_seed(2)
    with torch.no_grad():
        head = nets.value.model[-1]
        head.weight.normal_(0, 0.05, generator=generator)  # moderate, non-trivial values
    value_model = nets.value_model()
    loss = DreamerV3ValueLoss(value_model, value_loss="two_hot", slow_critic_regularization=1.0)
    SoftUpdate(loss, tau=0.02)  # the slow critic's updater (never stepped: the slow critic equals the critic)
    features = TensorDict(
        {
            "state": torch.randn(T, nets.state_dim, generator=generator).sign(),
            "belief": torch.randn(T, nets.belief_dim, generator=generator),
        },
        [T],
    )
    bootstrap = torch.randn(T, generator=generator) * 3
    sample = features.clone()
    sample.set("bootstrap", bootstrap)
    sample.set("next", batch["next"].select("reward", "done", "terminated"))
    horizon, lmbda = 333.0, 0.95
    ours = loss.replay_value_loss(sample.unsqueeze(0), horizon=horizon, lmbda=lmbda)["loss_replay_value"]

    # The authors' _lambda_return and replay critic loss, written out: R_{T-1} = boot_{T-1}, and for k < T-1
    # R_k = r_{k+1} + (1 - term_{k+1}) g [(1 - c_{k+1}) boot_{k+1} + c_{k+1} R_{k+1}], c = (1 - last) lambda.
    gamma = 1 - 1 / horizon
    reward = batch["next", "reward"].reshape(-1).double()
    last = batch["next", "done"].reshape(-1).double()
    term = batch["next", "terminated"].reshape(-1).double()
    boot = bootstrap.double()
    returns = [None] * T
    returns[T - 1] = boot[T - 1]
    for k in range(T - 2, -1, -1):
        cont = (1 - last[k + 1]) * lmbda
        returns[k] = reward[k + 1] + (1 - term[k + 1]) * gamma * ((1 - cont) * boot[k + 1] + cont * returns[k + 1])
    target = torch.stack(returns[: T - 1])
    with torch.no_grad():
        out = value_model(features.clone())
    logits, slow = out["state_value_logits"][: T - 1], out["state_value"][: T - 1, 0]  # slow critic = copy
    per_step = _two_hot_nll(logits, target) + _two_hot_nll(logits, slow)
    expected = ((1 - last[: T - 1]) * per_step).mean()
    torch.testing.assert_close(ours.double(), expected, rtol=1e-5, atol=1e-6)
    # Not vacuous: the episode's last frame (weight 0) sits inside the window, and the step before
    # it bootstraps from that frame alone (no lambda-mixing across the boundary).
    assert last[3] == 1 and batch["is_init"][4] and not batch["is_init"][:4].any()
    assert math.isclose(float(target[2]), float(reward[3] + gamma * boot[3]), rel_tol=1e-9)
