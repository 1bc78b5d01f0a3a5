from __future__ import annotations

import logging

import pytest
import torch

from torchrl_r2 import R2DreamerConfig, make_agent, make_sample
from torchrl_r2.training.guard import NonFiniteGuard, NonFiniteUpdateError, non_finite_entries

A = 2


def _config() -> R2DreamerConfig:
    return R2DreamerConfig(size="tiny", imagination_horizon=3, warmup_updates=0, lr=1e-3)


def _agent(guard=None):
    torch.manual_seed(0)
    return make_agent(_config(), action_dim=A, guard=guard)


def _batch(seed: int):
    return make_sample(_config(), action_dim=A, batch=2, length=4, generator=torch.Generator().manual_seed(seed))


def _state(agent) -> dict:
    """Parameters, buffers (slow critic, return normaliser) and optimiser moments, cloned."""
    state = {f"param/{n}": p.detach().clone() for n, p in agent.loss_module.named_parameters()}
    state.update({f"buffer/{n}": b.detach().clone() for n, b in agent.loss_module.named_buffers()})
    for index, moments in enumerate(agent.optimizer.state.values()):
        state.update({f"optim/{index}/{k}": v.detach().clone() for k, v in moments.items() if torch.is_tensor(v)})
    return state


def _assert_same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    different = [k for k in a if not torch.equal(a[k], b[k])]
    assert not different, different[:5]


def _update(agent, batch, seed: int):
    torch.manual_seed(seed)  # the same imagination noise for the runs compared
    return agent.update(batch)


class TestNonFiniteGuard:
    def test_finite_updates_are_unchanged(self):
        plain, guarded = _agent(), _agent(NonFiniteGuard())
        # The optimiser clips gradients in place (AGC): record their norm just before it steps.
        seen, step_ = [], guarded.optimizer.step

        def recording_step():
            grads = [p.grad.double().flatten() for p in guarded.loss_module.parameters() if p.grad is not None]
            seen.append(torch.cat(grads).norm())
            step_()

        guarded.optimizer.step = recording_step
        for step in range(2):
            a, b = _update(plain, _batch(step), step), _update(guarded, _batch(step), step)
        for key in a.keys():
            torch.testing.assert_close(a[key], b[key], rtol=0, atol=0)
        _assert_same(_state(plain), _state(guarded))
        # The guard's norm is the global L2 norm of the gradients the optimiser received: a float32 sum
        # over every entry against a float64 one, so a float32 tolerance (the order differs between CPUs).
        torch.testing.assert_close(b["grad_norm"].double(), seen[-1], rtol=1e-5, atol=0)

    @pytest.mark.parametrize("where", ["batch", "loss", "gradient"])
    def test_bad_update_is_skipped_without_a_trace(self, where, caplog):
        guard = NonFiniteGuard()
        agent = _agent(guard)
        _update(agent, _batch(0), 0)  # fills the optimiser moments
        batch = _batch(1)
        expected = {
            "batch": "batch: ('next', 'reward') (1 of 8 non-finite: nan)",
            "loss": "loss: loss_model_reward (1 of 1 non-finite: inf)",
            "gradient": "gradient of: encoder.layers.0.weight (1200 of 1200 non-finite: nan)",
        }[where]
        handle = None
        if where == "batch":
            batch["next", "reward"][0, 1] = float("nan")
        elif where == "loss":
            agent.loss_module.model_loss.lambda_reward = float("inf")
        else:
            weight = agent.nets.encoder.layers[0].weight
            handle = weight.register_hook(lambda grad: grad * float("nan"))
        before = _state(agent)  # after the fault: a weight set to inf is a buffer the update must not touch
        with caplog.at_level(logging.WARNING, logger="torchrl_r2.training.guard"):
            metrics = _update(agent, batch, 1)
        if handle is not None:
            handle.remove()
            # Only the gradient was bad: the losses were finite.
            assert all(torch.isfinite(metrics[k]) for k in metrics.keys() if k.startswith("loss_"))
        assert guard.last_skipped and guard.skipped == 1 and guard.consecutive == 1
        assert expected in guard.last_report
        assert expected in caplog.text and "learner update skipped" in caplog.text
        assert "replay_context" not in batch.keys()  # nothing to write back into replay
        _assert_same(before, _state(agent))

    def test_a_skip_leaves_the_run_as_if_the_batch_never_came(self):
        clean, guarded = _agent(), _agent(NonFiniteGuard())
        bad = _batch(7)
        bad["state"][1, 0, 0] = float("inf")
        _update(clean, _batch(0), 0)
        _update(clean, _batch(1), 2)
        _update(guarded, _batch(0), 0)
        _update(guarded, bad, 1)
        _update(guarded, _batch(1), 2)
        _assert_same(_state(clean), _state(guarded))
        assert guarded.stepper.guard.consecutive == 0 and guarded.stepper.guard.skipped == 1

    def test_stops_after_k_consecutive_skips(self):
        guard = NonFiniteGuard(max_consecutive_skips=3)
        agent = _agent(guard)
        bad = _batch(0)
        bad["action"][0, 0, 0] = float("nan")
        _update(agent, bad, 0)
        _update(agent, _batch(1), 1)  # a good update resets the run of skips
        assert (guard.skipped, guard.consecutive) == (1, 0)
        _update(agent, bad, 2)
        _update(agent, bad, 3)
        with pytest.raises(NonFiniteUpdateError, match=r"3 consecutive learner updates were non-finite.*batch: action"):
            _update(agent, bad, 4)
        assert guard.state_dict() == {"skipped": 4, "consecutive": 3}

    @pytest.mark.parametrize("bad", [False, True])
    def test_the_guard_is_a_hook_in_torchrl_own_step(self, bad, monkeypatch):
        from torchrl.trainers.algorithms import DreamerV3OptimizationStepper

        calls = []
        torchrl_step = DreamerV3OptimizationStepper.step

        def spying(stepper, trainer, sub_batch):
            calls.append(trainer)
            return torchrl_step(stepper, trainer, sub_batch)

        monkeypatch.setattr(DreamerV3OptimizationStepper, "step", spying)
        guard = NonFiniteGuard()
        agent = _agent(guard)
        batch = _batch(0)
        if bad:
            batch["action"][0, 0, 0] = float("nan")
        metrics = _update(agent, batch, 0)
        # TorchRL's step ran (and stopped before its optimiser step on a skip); the skip never escapes.
        assert calls == [None] and guard.last_skipped == bad and "grad_norm" in metrics.keys()
        assert ("replay_context" in batch.keys()) == (not bad)

    def test_optimiser_steps_outside_an_update_are_left_alone(self):
        guard = NonFiniteGuard()
        agent = _agent(guard)
        parameter = agent.nets.reward.model[0].weight
        parameter.grad = torch.full_like(parameter, float("nan"))
        agent.optimizer.step()  # not an update: the guard does not check it
        assert guard.skipped == 0 and not torch.isfinite(parameter).all()

    def test_check_module_names_the_parameter(self):
        agent = _agent()
        NonFiniteGuard.check_module(agent.loss_module)
        with torch.no_grad():
            agent.nets.projector.linear.weight[0, 0] = float("nan")
        with pytest.raises(NonFiniteUpdateError, match=r"projector\.linear\.weight \(1 of \d+ non-finite: nan\)"):
            NonFiniteGuard.check_module(agent.nets)
        with torch.no_grad():
            agent.loss_module.actor_loss.retnorm.high.fill_(float("inf"))
        with pytest.raises(NonFiniteUpdateError, match=r"retnorm\.high \(1 of 1 non-finite: inf\)"):
            NonFiniteGuard.check_module(agent.loss_module)

    def test_arguments_and_helpers(self):
        with pytest.raises(ValueError, match="max_consecutive_skips must be >= 1, got 0"):
            NonFiniteGuard(0)
        with pytest.raises(TypeError, match="max_consecutive_skips must be an int"):
            NonFiniteGuard(2.5)
        entries = [("x", torch.tensor([float("nan"), float("-inf"), 1.0])), ("i", torch.tensor([1])), ("g", None)]
        assert non_finite_entries(entries) == ["x (2 of 3 non-finite: nan/inf)"]
