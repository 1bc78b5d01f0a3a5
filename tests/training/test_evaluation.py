"""Return statistics, the seeded uniform random policy, the result line and the curve's baseline."""

from __future__ import annotations

import math
import statistics

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Binary, Bounded, Categorical, MultiCategorical, MultiOneHot, OneHot, Unbounded
from torchrl.envs.utils import RandomPolicy

from torchrl_r2.training.eval import (
    UniformRandomPolicy,
    final_return_line,
    return_statistics,
    save_curve,
    verdict,
)


class TestReturnStatistics:
    def test_against_the_statistics_module(self):
        returns = [12.5, 230.25, 0.0, 145.0, 99.75]
        stats = return_statistics(returns)
        assert stats["episodes"] == 5 and stats["returns"] == returns
        assert stats["return_mean"] == pytest.approx(statistics.fmean(returns), rel=1e-12)
        assert stats["return_std"] == pytest.approx(statistics.stdev(returns), rel=1e-12)  # ddof=1
        assert stats["return_stderr"] == pytest.approx(statistics.stdev(returns) / math.sqrt(5), rel=1e-12)

    def test_one_episode_has_no_spread(self):
        assert return_statistics([3.0]) == {
            "episodes": 1,
            "return_mean": 3.0,
            "return_std": 0.0,
            "return_stderr": 0.0,
            "returns": [3.0],
        }

    def test_no_episode(self):
        with pytest.raises(ValueError, match="at least one episode"):
            return_statistics([])


class TestUniformRandomPolicy:
    def test_seeded_in_the_box_and_leaves_the_global_rng_alone(self):
        spec = Bounded(torch.tensor([-1.0, 0.0]).expand(3, 2), torch.tensor([1.0, 5.0]).expand(3, 2), shape=(3, 2))
        torch.manual_seed(0)
        state = torch.get_rng_state()
        first = [UniformRandomPolicy(spec, seed=4)(TensorDict())["action"] for _ in range(2)]
        policy = UniformRandomPolicy(spec, seed=4)
        actions = torch.stack([policy(TensorDict())["action"] for _ in range(50)])
        assert torch.equal(torch.get_rng_state(), state)
        assert torch.equal(actions[0], first[0]) and torch.equal(first[0], first[1])
        assert not torch.equal(actions[0], actions[1])
        assert actions.shape == (50, 3, 2) and actions.dtype == torch.float32
        assert (actions[..., 0] >= -1).all() and (actions[..., 0] < 1).all()
        assert (actions[..., 1] >= 0).all() and (actions[..., 1] < 5).all()

    def test_draws_what_torchrl_draws_after_manual_seed(self):
        spec = Bounded(-1.0, 1.0, shape=(4, 6))
        ours = UniformRandomPolicy(spec, seed=11)
        torch.manual_seed(11)
        theirs = RandomPolicy(spec)
        for _ in range(5):
            torch.testing.assert_close(ours(TensorDict())["action"], theirs(TensorDict())["action"], rtol=0, atol=0)

    @pytest.mark.parametrize("spec", [Unbounded(3), Binary(3), Bounded(0, 4, shape=(2,), dtype=torch.int64)])
    def test_needs_a_supported_action_spec(self, spec):
        message = f"Categorical or MultiCategorical action spec; got {type(spec).__name__}"
        with pytest.raises(TypeError, match=message):
            UniformRandomPolicy(spec, seed=0)

    def test_one_hot_actions_are_uniform_over_the_classes(self):
        policy = UniformRandomPolicy(OneHot(4, shape=(2000, 4)), seed=3)
        action = policy(TensorDict())["action"]
        assert action.dtype == torch.bool and (action.sum(-1) == 1).all()
        # (4,) class frequencies, each about 1/4 (binomial std about 0.01)
        frequency = action.float().mean(0)
        assert (frequency - 0.25).abs().max() < 0.04
        again = UniformRandomPolicy(OneHot(4, shape=(2000, 4)), seed=3)(TensorDict())["action"]
        assert torch.equal(action, again)

    def test_multi_discrete_actions(self):
        one_hot = UniformRandomPolicy(MultiOneHot([2, 3], shape=(500, 5)), seed=0)(TensorDict())["action"]
        assert one_hot.shape == (500, 5)
        assert (one_hot[:, :2].sum(-1) == 1).all() and (one_hot[:, 2:].sum(-1) == 1).all()
        assert one_hot[:, 2:].float().mean(0).min() > 0.25
        index = UniformRandomPolicy(MultiCategorical([2, 3], shape=(500, 2)), seed=0)(TensorDict())["action"]
        assert index.dtype == torch.int64
        assert set(index[:, 0].tolist()) == {0, 1} and set(index[:, 1].tolist()) == {0, 1, 2}
        single = UniformRandomPolicy(Categorical(5, shape=(500,)), seed=0)(TensorDict())["action"]
        assert single.shape == (500,) and set(single.tolist()) == set(range(5))


class TestFinalReturnLine:
    def test_with_a_baseline_it_says_what_to_conclude(self):
        final, random = return_statistics([230.0, 180.0, 200.0]), return_statistics([108.0, -12.5, 40.0, 60.0])
        # Written from the formulas: se = std / sqrt(n), threshold = random mean + 3 se, z on both se.
        se_final, se_random = (
            statistics.stdev([230.0, 180.0, 200.0]) / 3**0.5,
            statistics.stdev([108.0, -12.5, 40.0, 60.0]) / 2,
        )
        threshold = 48.875 + 3 * se_random
        z = (203.333333 - 48.875) / (se_final**2 + se_random**2) ** 0.5
        line = final_return_line(final, random)
        assert line == (
            f"learned: final return 203.3 (se {se_final:.1f}, 3 episodes) vs random 48.9 (se {se_random:.1f}, "
            f"4 episodes), z {z:.1f}, above the threshold {threshold:.1f} (random + 3 se)"
        )
        assert verdict(final, random) == {
            "learned": True,
            "threshold": pytest.approx(threshold),
            "z": pytest.approx(z, rel=1e-6),
        }

    def test_not_learned_gives_the_likely_reason(self):
        random = return_statistics([80.0, 100.0, 120.0])  # mean 100, se 11.5: threshold 134.6
        below = final_return_line(return_statistics([70.0, 72.0]), random)
        assert below.startswith("not above random yet: ") and "below the threshold 134.6" in below
        assert "below random's mean" in below and "curve.png" in below
        between = final_return_line(return_statistics([120.0, 126.0]), random)
        assert between.startswith("not above random yet: ") and "above random's mean, but not by 3" in between
        assert not verdict(return_statistics([134.0, 134.0]), random)["learned"]  # at the bar is not above it
        assert verdict(return_statistics([135.0, 135.0]), random)["learned"]

    def test_z_without_spread(self):
        same = return_statistics([5.0, 5.0])
        assert verdict(return_statistics([6.0, 6.0]), same) == {"learned": True, "threshold": 5.0, "z": math.inf}
        assert verdict(same, same) == {"learned": False, "threshold": 5.0, "z": 0.0}

    def test_without_a_baseline(self):
        assert final_return_line(return_statistics([1.0, 2.0])) == "final return 1.5 +- 0.7 (2)"


def test_curve_draws_the_random_baseline(tmp_path, monkeypatch):
    import matplotlib.axes

    lines = []
    axhline = matplotlib.axes.Axes.axhline

    def recording(self, y=0, *args, **kwargs):
        lines.append((y, kwargs.get("label")))
        return axhline(self, y, *args, **kwargs)

    monkeypatch.setattr(matplotlib.axes.Axes, "axhline", recording)
    history = [{"frames": 0, "returns": [0.0, 1.0]}, {"frames": 100, "returns": [5.0, 9.0, 7.0]}]
    save_curve(history, tmp_path / "plain.png")
    assert lines == []
    save_curve(history, tmp_path / "curve.png", random_baseline=3.25)
    assert lines == [(3.25, "random policy (mean 3.2)")]
    assert (tmp_path / "curve.png").stat().st_size > 0


def test_evaluation_leaves_the_callers_random_stream_alone():
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    import torchrl  # noqa: F401  (torchrl before dm_control)

    pytest.importorskip("dm_control")
    from torchrl_r2 import DreamerNets, R2DreamerConfig
    from torchrl_r2.training import RunConfig, RunEnvSettings
    from torchrl_r2.training.eval import evaluate
    from torchrl_r2.training.run_env import make_run_env

    model = R2DreamerConfig(size="tiny")
    train = RunConfig(env=RunEnvSettings(task="cartpole_balance", from_pixels=False, time_limit=20))
    policy = DreamerNets(model, 1, (5,)).acting_policy()
    env = make_run_env(model, train, 0)
    torch.manual_seed(0)
    expected = torch.rand(3)
    torch.manual_seed(0)
    first = evaluate(policy, env, 10)  # samples posterior latents: from a fork of the global state
    assert torch.equal(torch.rand(3), expected)
    torch.manual_seed(0)  # the same global state and a fresh env with the same seed: the same episode
    assert evaluate(policy, make_run_env(model, train, 0), 10)["returns"] == first["returns"]


def test_evaluation_builds_no_autograd_graph():
    # The policy's parameters require grad; a rollout that kept each step's graph held every activation of
    # every env and step (a 600-frame Atari run with 10 final episodes peaked at 4.6 GB, 2.2 GB without).
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    import torchrl  # noqa: F401  (torchrl before dm_control)

    pytest.importorskip("dm_control")
    from torchrl_r2 import DreamerNets, R2DreamerConfig
    from torchrl_r2.training import RunConfig, RunEnvSettings
    from torchrl_r2.training.eval import evaluate
    from torchrl_r2.training.run_env import make_run_env

    model = R2DreamerConfig(size="tiny")
    train = RunConfig(env=RunEnvSettings(task="cartpole_balance", from_pixels=False, time_limit=20))
    nets = DreamerNets(model, 1, (5,))
    policy = nets.acting_policy()
    grad_enabled = []
    handle = nets.actor.register_forward_hook(lambda module, args, out: grad_enabled.append(torch.is_grad_enabled()))
    try:
        evaluate(policy, make_run_env(model, train, 0), 5)
    finally:
        handle.remove()
    assert grad_enabled and not any(grad_enabled)
    assert all(p.requires_grad for p in nets.actor.parameters())  # the caller's parameters are untouched


def test_a_failing_random_baseline_worker_raises_its_error_in_the_run():
    from torchrl_r2.training import RunConfig
    from torchrl_r2.training.eval import RandomBaselineProcess

    train = RunConfig.from_overrides(
        {"env.task": "cartpole_swingup", "eval.final_episodes": 2, "eval.random_episodes": 2}
    )
    job = RandomBaselineProcess(train, seed=0, episode_steps=-1, extras={})  # a negative episode length
    with pytest.raises(RuntimeError, match="random baseline's worker process failed") as caught:
        job.result()
    assert caught.value.__cause__ is not None


def build_cartpole_alias(task, settings):
    from torchrl_r2.envs.dmc import build_dmc

    return build_dmc("cartpole_swingup", settings)


def test_the_random_baseline_worker_knows_a_suite_registered_at_run_time():
    from torchrl_r2.envs import SUITES, Suite, register_suite
    from torchrl_r2.training import RunConfig
    from torchrl_r2.training.eval import RandomBaselineProcess, random_baseline_result

    dmc = SUITES["dmc"]
    suite = Suite(
        name="cartpole_alias",
        title="An alias of DMC's cartpole",
        build=build_cartpole_alias,
        time_limit=dmc.time_limit,
        action_repeat=dmc.action_repeat,
        tasks=("cartpole_swingup_alias",),
        observation_keys=dmc.observation_keys,
        settings=dmc.settings,
    )
    register_suite(suite)
    try:
        train = RunConfig.from_overrides(
            {"env.task": "cartpole_swingup_alias", "eval.final_episodes": 2, "eval.random_episodes": 2}
        )
        job = RandomBaselineProcess.start(train, seed=3, episode_steps=5, suite=suite)
        assert job is not None  # a module-level builder pickles
        assert job.result()["returns"] == random_baseline_result(train, 3, 5, {})["returns"]
        unpicklable = Suite(
            name="lambda_suite",
            title="Lambda",
            build=lambda task, settings: None,
            time_limit=10,
            action_repeat=1,
            tasks=("lambda_task",),
        )
        assert RandomBaselineProcess.start(train, seed=3, episode_steps=5, suite=unpicklable) is None
    finally:
        SUITES.unregister("cartpole_alias")
