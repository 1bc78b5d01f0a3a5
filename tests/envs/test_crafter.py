"""Tests for torchrl_r2.envs.crafter: CrafterEnv, make_env, the suite entry, achievements and the score.

The reference is crafter itself: a raw ``crafter.Env`` with the same seed and the same
actions must give the same frames, rewards and episode ends. Seed 1 with the actions
of ``numpy.random.default_rng(1)`` unlocks ``wake_up`` (step 47), ``collect_sapling``
and ``place_plant`` and dies at step 179 (checked against crafter in the tests).
"""

from __future__ import annotations

import math
import statistics

import numpy as np
import pytest
import torch
import torchrl  # noqa: F401  (torchrl before the simulators)
from torchrl.data import Categorical, OneHot
from torchrl.envs.utils import check_env_specs

crafter = pytest.importorskip("crafter")

from torchrl_r2.envs import SUITES, make_env, suite_of  # noqa: E402
from torchrl_r2.envs.crafter import (  # noqa: E402
    ACHIEVEMENT_FLAGS,
    CRAFTER,
    CRAFTER_ACHIEVEMENTS,
    CRAFTER_TASKS,
    CrafterEnv,
    build_crafter,
    crafter_score,
    evaluation_crafter_score,
)
from torchrl_r2.training.eval import episode_extras  # noqa: E402

SEED = 1
EYE = torch.eye(17)


def _actions(count: int, seed: int = SEED) -> np.ndarray:
    return np.random.default_rng(seed).integers(17, size=count)


class _Replay:
    """A policy that writes the one-hot of the next action of a fixed sequence."""

    def __init__(self, actions):
        self.actions = iter(actions)

    def __call__(self, td):
        return td.set("action", EYE[int(next(self.actions))])


def _rollout(env, actions, *, break_when_any_done=True):
    return env.rollout(len(actions), _Replay(actions), break_when_any_done=break_when_any_done)


class _SortedCrafter(crafter.Env):
    """crafter.Env with its chunks' creatures in position order: reproducible (see CrafterEnv's docstring)."""

    def _balance_chunk(self, chunk, objs):
        super()._balance_chunk(chunk, sorted(objs, key=lambda obj: (int(obj.pos[0]), int(obj.pos[1]))))


def _raw_episode(actions, seed: int = SEED, reward: bool = True):
    """Crafter's own episode: frames (reset first), rewards, infos, until done or the actions run out."""
    env = _SortedCrafter(size=(64, 64), reward=reward, seed=seed)
    frames, rewards, infos = [env.reset()], [], []
    for action in actions:
        frame, rew, done, info = env.step(int(action))
        frames.append(frame), rewards.append(rew), infos.append(info)
        if done:
            break
    return frames, rewards, infos


@pytest.fixture(scope="module")
def death():
    """One whole episode of seed 1 (death at step 179) through make_env and through crafter itself."""
    actions = _actions(400)
    rollout = _rollout(make_env("crafter_reward", seed=SEED), actions)
    return rollout, _raw_episode(actions)


class TestSpecsAndKeys:
    def test_specs_keys_and_dtypes(self):
        env = make_env("crafter_reward", seed=0, time_limit=5)
        check_env_specs(env)
        assert isinstance(env.base_env, CrafterEnv)
        assert isinstance(env.action_spec, OneHot) and env.action_spec.shape == (17,)
        base = env.base_env.action_spec
        assert isinstance(base, Categorical) and base.n == 17 and base.dtype == torch.int64
        keys = set(env.observation_spec.keys())
        assert keys == {"pixels", "is_init", *ACHIEVEMENT_FLAGS}
        td = env.reset()
        assert td["pixels"].shape == (3, 64, 64) and td["pixels"].dtype == torch.uint8
        assert not any(td[flag].item() for flag in ACHIEVEMENT_FLAGS)
        out = env.rand_step(td)["next"]
        assert out["reward"].dtype == torch.float32 and out["reward"].shape == (1,)
        assert all(out[flag].dtype == torch.bool and out[flag].shape == (1,) for flag in ACHIEVEMENT_FLAGS)

    def test_achievement_names_are_crafters(self):
        assert CRAFTER_ACHIEVEMENTS == tuple(crafter.constants.achievements) and len(CRAFTER_ACHIEVEMENTS) == 22
        assert ACHIEVEMENT_FLAGS[0] == "achievement_collect_coal"

    def test_image_size_and_render(self):
        env = make_env("crafter_reward", image_size=32, time_limit=5)
        td = env.reset()
        assert td["pixels"].shape == (3, 32, 32)
        frame = env.base_env.render()
        assert frame.shape == (32, 32, 3) and frame.dtype == np.uint8
        assert torch.equal(td["pixels"], torch.from_numpy(frame).permute(2, 0, 1))

    def test_no_state_vector(self):
        with pytest.raises(ValueError, match=r"Crafter \('crafter_reward'\) has no state vector"):
            make_env("crafter_reward", from_pixels=False)
        with pytest.raises(ValueError, match=r"task 'crafter' is in no suite \(did you mean 'crafter_reward'"):
            make_env("crafter")
        with pytest.raises(ValueError, match="one of the Crafter tasks"):
            build_crafter("crafter", CRAFTER.resolved())
        with pytest.raises(ValueError, match="image_size must be >= 18 for Crafter"):
            make_env("crafter_reward", image_size=16)
        with pytest.raises(ValueError, match="length .* must be a positive int, got 0"):
            CrafterEnv(length=0)
        with pytest.raises(ValueError, match="time_limit must be an int >= action_repeat"):
            CrafterEnv(action_repeat=4, time_limit=2)


class TestSuiteEntry:
    def test_entry(self):
        suite = SUITES["crafter"]
        assert (suite.title, suite.time_limit, suite.action_repeat) == ("Crafter", 1000, 1)
        assert suite.tasks == CRAFTER_TASKS == ("crafter_reward", "crafter_noreward")
        assert suite.observation_keys == ("pixels",) and suite.accepts is None
        assert list(suite.extras) == list(ACHIEVEMENT_FLAGS)
        assert suite.extras["achievement_collect_wood"] == "unlocked_collect_wood"
        assert set(suite.metrics) == {"crafter_score"}

    def test_claims_only_its_names(self):
        for task in CRAFTER_TASKS:
            assert suite_of(task).name == "crafter"
        suite = SUITES["crafter"]
        others = [s for s in SUITES.values() if s is not suite]
        assert not any(s.claims(task) for s in others for task in CRAFTER_TASKS)
        assert not any(suite.claims(task) for s in others for task in s.tasks)
        for name in ("crafter", "crafter_reward_v1", "Crafter_reward"):
            with pytest.raises(ValueError, match="is in no suite"):
                suite_of(name)

    def test_defaults(self):
        env = make_env("crafter_noreward")
        assert env.base_env.max_agent_steps == 1000 and env.base_env.action_repeat == 1
        assert env.base_env.crafter_env._length == 10000  # Crafter's own length, kept


class TestAgainstCrafter:
    def test_frames_rewards_and_death_match_crafter(self, death):
        rollout, (frames, rewards, infos) = death
        steps = len(rewards)
        assert rollout.shape == (steps,) and steps == 179
        expected = torch.from_numpy(np.stack(frames)).permute(0, 3, 1, 2)
        assert torch.equal(rollout["pixels"], expected[:-1])
        assert torch.equal(rollout["next", "pixels"], expected[1:])
        assert rollout["next", "reward"].squeeze(-1).tolist() == pytest.approx(rewards)

    def test_terminal_on_death(self, death):
        rollout, (_, _, infos) = death
        assert infos[-1]["discount"] == 0.0 and all(info["discount"] == 1.0 for info in infos[:-1])
        terminated = rollout["next", "terminated"].squeeze(-1)
        assert terminated[-1] and not terminated[:-1].any()
        assert not rollout["next", "truncated"].any()

    def test_flags_on_the_step_of_the_first_unlock(self, death):
        rollout, (_, _, infos) = death
        for flag, name in zip(ACHIEVEMENT_FLAGS, CRAFTER_ACHIEVEMENTS):
            counts = [info["achievements"][name] for info in infos]
            first = next((i for i, count in enumerate(counts) if count > 0), None)
            expected = [i == first for i in range(len(infos))]
            assert rollout["next", flag].squeeze(-1).tolist() == expected, name
        unlocked = [name for flag, name in zip(ACHIEVEMENT_FLAGS, CRAFTER_ACHIEVEMENTS) if rollout["next", flag].any()]
        assert unlocked == ["collect_sapling", "place_plant", "wake_up"]
        assert rollout["next", "achievement_wake_up"].squeeze(-1).nonzero().item() == 46

    def test_per_episode_aggregation(self, death):
        rollout, (_, _, infos) = death
        done = rollout["next", "done"].reshape(1, -1)
        result = episode_extras(rollout.unsqueeze(0), done, SUITES["crafter"].extras)
        for flag, name in zip(ACHIEVEMENT_FLAGS, CRAFTER_ACHIEVEMENTS):
            assert result[f"unlocked_{name}"] == [infos[-1]["achievements"][name] > 0]
            assert result[f"{flag}_rate"] == float(infos[-1]["achievements"][name] > 0)
        expected = math.exp(3 * math.log(101) / 22) - 1  # 3 of 22 achievements in every episode
        assert evaluation_crafter_score(result) == pytest.approx(expected)


class TestEpisodeEnds:
    def test_truncation_at_the_time_limit(self):
        rollout = make_env("crafter_reward", seed=SEED, time_limit=7).rollout(20)
        assert rollout.shape == (7,)
        assert rollout["next", "truncated"].squeeze(-1).tolist() == [False] * 6 + [True]
        assert not rollout["next", "terminated"].any()

    def test_crafters_own_end_is_a_truncation(self):
        env = CrafterEnv(seed=SEED, length=5, time_limit=1000)
        rollout = env.rollout(20)
        assert rollout.shape == (5,) and rollout["next", "truncated"][-1].item()
        assert not rollout["next", "terminated"].any()

    def test_action_repeat_sums_and_stops_at_death(self):
        actions = _actions(300)
        _, rewards, infos = _raw_episode(np.repeat(actions, 2))  # each action twice
        rollout = _rollout(make_env("crafter_reward", seed=SEED, action_repeat=2), actions)
        assert infos[-1]["discount"] == 0.0 and rollout.shape == (math.ceil(len(rewards) / 2),)
        assert rollout["next", "terminated"][-1].item() and not rollout["next", "truncated"].any()
        pairs = [sum(rewards[i : i + 2]) for i in range(0, len(rewards), 2)]
        assert rollout["next", "reward"].squeeze(-1).tolist() == pytest.approx(pairs)


class TestNoReward:
    def test_zero_reward_and_the_same_achievements(self, death):
        rollout, _ = death
        actions = _actions(400)
        silent = _rollout(make_env("crafter_noreward", seed=SEED), actions)
        assert (rollout["next", "reward"] != 0).any()
        assert (silent["next", "reward"] == 0).all()
        assert silent.shape == rollout.shape and silent["next", "terminated"][-1].item()
        for flag in ACHIEVEMENT_FLAGS:
            assert torch.equal(silent["next", flag], rollout["next", flag])


class TestSeeding:
    def test_same_seed_same_episodes(self):
        actions = _actions(20, seed=3)
        first = _rollout(make_env("crafter_reward", seed=5, time_limit=10), actions, break_when_any_done=False)
        again = _rollout(make_env("crafter_reward", seed=5, time_limit=10), actions, break_when_any_done=False)
        other = _rollout(make_env("crafter_reward", seed=6, time_limit=10), actions, break_when_any_done=False)
        # Two episodes each (auto-reset at step 10): the second world differs from the first.
        assert torch.equal(first["pixels"], again["pixels"])
        assert not torch.equal(first["pixels"][0], first["pixels"][10])
        assert not torch.equal(first["pixels"][0], other["pixels"][0])

    def test_episodes_do_not_depend_on_the_order_of_a_chunks_creatures(self, monkeypatch):
        # Crafter lists a chunk's creatures from a set (memory-address order) before a
        # random despawn. Hand them over in shuffled orders: plain Crafter's worlds then
        # differ, CrafterEnv's stay the same.
        chunks = crafter.engine.World.chunks

        def states(make, shuffle_seed):
            rng = np.random.default_rng(shuffle_seed)

            def shuffled(world):
                by_position = {
                    key: sorted(objs, key=lambda obj: tuple(obj.pos)) for key, objs in chunks.fget(world).items()
                }
                return {key: [objs[i] for i in rng.permutation(len(objs))] for key, objs in by_position.items()}

            monkeypatch.setattr(crafter.engine.World, "chunks", property(shuffled))
            env, seen = make(), []
            env.reset()
            for action in _actions(120):
                env.step(int(action))
                seen.append(sorted((type(obj).__name__, *map(int, obj.pos)) for obj in env._world.objects))
            return seen

        plain = [states(lambda: crafter.Env(size=(64, 64), seed=SEED), seed) for seed in (0, 1)]
        assert plain[0] != plain[1]
        ours = [states(lambda: CrafterEnv(seed=SEED).crafter_env, seed) for seed in (0, 1)]
        assert ours[0] == ours[1]

    def test_set_seed_restarts_the_world_sequence(self):
        env = make_env("crafter_reward", seed=0, time_limit=3)
        env.rollout(3)
        env.set_seed(5)
        reseeded = env.reset()["pixels"]
        fresh = make_env("crafter_reward", seed=5, time_limit=3).reset()["pixels"]
        assert torch.equal(reseeded, fresh)
        # The reference's first world of seed 5.
        expected = crafter.Env(size=(64, 64), seed=5).reset()  # no creature moves before the first step
        assert torch.equal(fresh, torch.from_numpy(expected).permute(2, 0, 1))


class TestCrafterScore:
    @staticmethod
    def _independent(rates_percent):
        # Hafner (2021), Eq. 1: the geometric mean of 1 + s_i, minus 1.
        return statistics.geometric_mean([1.0 + rate for rate in rates_percent]) - 1.0

    def test_against_an_independent_computation(self):
        rng = np.random.default_rng(0)
        for _ in range(20):
            rates = rng.uniform(0, 100, size=22) * (rng.uniform(size=22) < 0.6)
            assert crafter_score(rates) == pytest.approx(self._independent(rates), rel=1e-12)

    def test_golden_values(self):
        assert crafter_score([0.0] * 22) == 0.0
        assert crafter_score([100.0] * 22) == pytest.approx(100.0)
        assert crafter_score([3.0, 0.0]) == pytest.approx(1.0)  # sqrt(4 * 1) - 1
        # Below the arithmetic mean: one mastered achievement of 22 counts little.
        assert crafter_score([100.0] + [0.0] * 21) == pytest.approx(101 ** (1 / 22) - 1)

    @pytest.mark.parametrize("rates", [[], [[1.0, 2.0]], [101.0], [-1.0], [float("nan")]])
    def test_bad_rates(self, rates):
        with pytest.raises(ValueError, match="crafter_score needs|percentages in"):
            crafter_score(rates)

    def test_evaluation_score_reads_fractions(self):
        record = {f"{flag}_rate": 0.5 for flag in ACHIEVEMENT_FLAGS}
        assert evaluation_crafter_score(record) == pytest.approx(50.0)
        del record["achievement_wake_up_rate"]
        with pytest.raises(KeyError, match="'achievement_wake_up_rate' is missing"):
            evaluation_crafter_score(record)
