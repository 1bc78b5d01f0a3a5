"""docs/torchrl_script.md: our losses inside the pipeline TorchRL's own DreamerV3 script builds.

The pipeline is built from TorchRL's public classes as the script builds it
(``tests/dreamer_v3_parts.py``): a Pendulum ``GymEnv`` with ``DoubleToFloat``,
``StepCounter`` and ``InitTracker``, a ``Collector`` with the recurrent acting
policy, a ``ReplayBuffer`` of ``SliceSampler`` slices, a ``DreamerEnv`` over the prior
in a ``TensorDictSequential``, ``DreamerV3ValueLoss`` with a slow critic, three Adam
optimisers. Then the page's edit: a projector in the world model,
``BarlowTwinsWorldModelLoss`` and ``ImaginationActorLoss`` with the script's
arguments, and ``loss_model_barlow`` read in place of ``loss_model_reco``.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers.samplers import SliceSampler
from torchrl.envs import DoubleToFloat, InitTracker, StepCounter, TransformedEnv
from torchrl.envs.libs.gym import GymEnv
from torchrl.objectives import DreamerV3ValueLoss
from torchrl.objectives.utils import SoftUpdate, ValueEstimators

import dreamer_v3_parts as parts
from torchrl_r2.objectives import BarlowTwinsWorldModelLoss, ImaginationActorLoss

PAGE = Path(__file__).resolve().parents[1] / "docs" / "torchrl_script.md"
BATCH, LENGTH, HORIZON, UPDATES = 4, 8, 5, 6


def _env(seed: int) -> TransformedEnv:
    env = TransformedEnv(GymEnv("Pendulum-v1", device="cpu"))
    for transform in (DoubleToFloat(), StepCounter(max_steps=50), InitTracker()):
        env.append_transform(transform)
    env.set_seed(seed)
    return env


def _learner(nets):
    world_model = parts.world_model(nets, decoder=False, projector=True)
    model_loss = BarlowTwinsWorldModelLoss(  # the script's arguments, unchanged
        world_model,
        num_reward_bins=parts.SIZES.bins,
        free_bits=1.0,
        kl_mode="separate",
        lambda_dynamic=1.0,
        lambda_representation=0.1,
        unimix=0.01,
        lambda_continue=1.0,
        continue_target_scale=1 - 1 / 333,
        global_average=False,
    )
    model_loss.set_keys(pixels="observation")
    actor_model, value_model = parts.actor(nets), parts.value(nets)
    with torch.no_grad():  # materialise the lazy shapes, as the script does
        warmup = TensorDict({"state": torch.zeros(1, parts.STATE), "belief": torch.zeros(1, parts.SIZES.belief)}, [1])
        actor_model(warmup.clone())
        value_model(warmup.clone())
    actor_loss = ImaginationActorLoss(
        actor_model,
        value_model,
        parts.imagination_env(nets, _env(1)),
        continuation_model=parts.continuation(nets),
        imagination_horizon=HORIZON,
        use_reinforce=True,
        return_normalization_rate=0.01,
        return_normalization_min_scale=1.0,
    )
    actor_loss.make_value_estimator(ValueEstimators.TDLambda, gamma=1.0, lmbda=0.95)
    value_loss = DreamerV3ValueLoss(
        value_model,
        value_loss="two_hot",
        num_value_bins=parts.SIZES.bins,
        actor_loss=actor_loss,
        slow_critic_regularization=1.0,
    )
    return model_loss, actor_loss, value_loss


def _replay(nets) -> ReplayBuffer:
    collector = Collector(
        parts.with_recurrent_state(_env(2)),
        parts.acting_policy(nets),
        frames_per_batch=100,
        total_frames=200,
    )
    buffer = ReplayBuffer(
        storage=LazyTensorStorage(max_size=1000),
        sampler=SliceSampler(slice_len=LENGTH, traj_key=("collector", "traj_ids")),
        batch_size=BATCH * LENGTH,
    )
    for data in collector:
        keys = [
            "action",
            "is_init",
            ("next", "observation"),
            ("next", "reward"),
            ("next", "terminated"),
            ("collector", "traj_ids"),
        ]
        buffer.extend(data.select(*keys).reshape(-1))
    collector.shutdown()
    return buffer


def _update(model_loss, actor_loss, value_loss, optimisers, updater, sample) -> dict[str, float]:
    """One update as the script runs it: world model, then actor, then critic."""
    sample.set("state", torch.zeros(BATCH, LENGTH, parts.STATE))
    sample.set("belief", torch.zeros(BATCH, LENGTH, parts.SIZES.belief))
    m_td, model_out = model_loss(sample)
    model_kl = m_td["loss_model_dynamic"] + m_td["loss_model_representation"]
    total = (model_kl + m_td["loss_model_barlow"] + m_td["loss_model_reward"] + m_td["loss_model_continue"]).squeeze()
    posterior = model_out.get("next").select("state", "belief").detach().reshape(-1)
    losses = [total]
    a_td, fake_data = actor_loss(posterior)
    losses.append(a_td["loss_actor"])
    v_td, _ = value_loss(fake_data.detach())
    losses.append(v_td["loss_value"])
    for loss, optimiser in zip(losses, optimisers):
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()
    updater.step()
    return {"barlow": m_td["loss_model_barlow"].item(), "actor": a_td["loss_actor"].item(), "total": total.item()}


class TestTorchRLScriptPipeline:
    def test_trains_with_our_losses(self):
        torch.manual_seed(0)
        nets = parts.nets(3, 1)
        model_loss, actor_loss, value_loss = _learner(nets)
        optimisers = [
            torch.optim.Adam(module.parameters(), lr=1e-3)
            for module in (model_loss, actor_loss.actor_model, value_loss)
        ]
        updater = SoftUpdate(value_loss, tau=0.02)
        buffer = _replay(nets)
        projector = nets.projector.linear.weight.detach().clone()
        history = [
            _update(model_loss, actor_loss, value_loss, optimisers, updater, buffer.sample().reshape(BATCH, LENGTH))
            for _ in range(UPDATES)
        ]
        assert all(torch.isfinite(torch.tensor(list(step.values()))).all() for step in history)
        assert history[-1]["total"] < history[0]["total"] - 0.2  # the world model learns (6.95 -> 6.52)
        assert not torch.equal(nets.projector.linear.weight, projector)  # the projector is trained
        # The discount is in the continue target (gamma is 1): the first imagined weights are c_0 < 1.
        _, imagined = actor_loss(
            TensorDict({"state": torch.zeros(2, parts.STATE), "belief": torch.zeros(2, parts.SIZES.belief)}, [2])
        )
        assert (imagined["discount_weight"][:, 0] == imagined["continuation"][:, 0]).all()


class TestPage:
    def _diff(self) -> list[str]:
        text = PAGE.read_text()
        return re.search(r"```diff\n(.*?)```", text, re.S).group(1).splitlines()

    def test_edit_has_at_most_ten_changed_lines(self):
        diff = [line for line in self._diff() if not line.startswith(("---", "+++", "@@"))]
        added = [line for line in diff if line.startswith("+")]
        removed = [line for line in diff if line.startswith("-")]
        # An edited line is one removed and one added; the page states the count.
        changed = len(added)
        assert len(removed) <= changed <= 10
        assert f"{changed} lines of the script change" in PAGE.read_text()

    def test_edit_imports_what_it_uses(self):
        imports = [line[1:] for line in self._diff() if line.startswith("+from torchrl_r2")]
        assert imports
        for line in imports:
            exec(line, {})

    @pytest.mark.parametrize(
        "name",
        [
            "loss_model_reco",
            "loss_model_barlow",
            "continue_target_scale",
            "discount_first_step",
            '("next", "projection")',
        ],
    )
    def test_page_names(self, name):
        assert name in PAGE.read_text()
