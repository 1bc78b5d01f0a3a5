"""The Atari 100k suite: AtariEnv against the raw ALE, no-op starts, lives, limits, the suite table, a short run."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import torchrl  # noqa: F401  (torchrl before the simulators)
from torchrl.data import Categorical, OneHot
from torchrl.envs.utils import check_env_specs

ale_py = pytest.importorskip("ale_py")
PIL = pytest.importorskip("PIL")

from PIL import Image  # noqa: E402

from torchrl_r2 import R2DreamerConfig  # noqa: E402
from torchrl_r2.envs import ATARI100K_TASKS, DMC_TASKS, METAWORLD_TASKS, SUITES, make_env, suite_of  # noqa: E402
from torchrl_r2.envs.atari import AtariEnv, atari_game, is_atari_task  # noqa: E402
from torchrl_r2.training import RunEnvSettings, Trainer  # noqa: E402


def raw_ale(game: str):
    """An ALE with the settings AtariEnv uses, built here without it."""
    ale_py.ALEInterface.setLoggerMode(ale_py.LoggerMode.Error)
    ale = ale_py.ALEInterface()
    ale.setFloat("repeat_action_probability", 0.0)
    ale.loadROM(ale_py.roms.get_rom_path(game))
    return ale


def resize(screen: np.ndarray, size: int = 64) -> np.ndarray:
    """(210, 160, 3) -> (3, size, size), PIL bilinear (the reference's resize)."""
    return np.asarray(Image.fromarray(screen).resize((size, size), Image.BILINEAR)).transpose(2, 0, 1)


class TestSpecs:
    def test_keys_specs_and_dtypes(self):
        env = make_env("atari_pong")
        check_env_specs(env)
        base = env.base_env
        assert isinstance(base, AtariEnv) and base.game == "pong"
        assert (base.action_repeat, base.max_agent_steps, base.noop_max) == (4, 27_000, 30)
        assert base.ale.getFloat("repeat_action_probability") == 0.0
        assert isinstance(base.action_spec, Categorical) and base.action_spec.n == 6
        assert isinstance(env.action_spec, OneHot) and env.action_spec.shape == (6,)  # made one-hot
        td = env.rand_step(env.reset())
        assert set(td.keys()) >= {"pixels", "is_init", "done", "terminated", "truncated", "action"}
        assert "observation" not in td.keys()
        assert td["pixels"].shape == (3, 64, 64) and td["pixels"].dtype == torch.uint8
        assert td["next", "reward"].dtype == torch.float32 and td["next", "reward"].shape == (1,)
        assert td["next", "done"].dtype == torch.bool and td["is_init"].item()

    def test_reset_step_and_render(self):
        env = make_env("atari_breakout", image_size=32, seed=1)
        td = env.reset()
        for _ in range(5):
            td = env.rand_step(td)["next"]
        frame = env.base_env.render()
        assert frame.shape == (32, 32, 3) and frame.dtype == np.uint8 and frame.std() > 0
        assert torch.equal(td["pixels"], torch.from_numpy(frame.transpose(2, 0, 1).copy()))

    @pytest.mark.parametrize("game, size", [("pong", 6), ("breakout", 4), ("ms_pacman", 9), ("boxing", 18)])
    def test_minimal_action_set_size(self, game, size):
        env = make_env(f"atari_{game}")
        assert env.action_spec.shape == (size,) == (len(raw_ale(game).getMinimalActionSet()),)
        assert env.base_env.base_action_names()[0] == "NOOP"

    def test_pixels_only_and_bad_settings(self):
        with pytest.raises(ValueError, match="has no state vector"):
            make_env("atari_pong", from_pixels=False)
        with pytest.raises(ValueError, match="noop_max must be an int >= 0"):
            AtariEnv("pong", noop_max=-1)
        with pytest.raises(ValueError, match="ale-py has no ROM 'nope'"):
            AtariEnv("nope")


class TestDynamics:
    def test_action_repeat_max_pools_the_last_two_screens(self):
        """Each step equals 4 raw ALE frames with the screens of frames 3 and 4 max-pooled, then resized."""
        env = AtariEnv("pong", seed=3)
        ale = raw_ale("pong")
        actions = ale.getMinimalActionSet()
        td = env.reset()
        ale.reset_game()
        for _ in range(env.noops):
            ale.act(ale_py.Action.NOOP)
        np.testing.assert_array_equal(td["pixels"].numpy(), resize(ale.getScreenRGB()))
        rng = np.random.default_rng(0)
        pooled_differs = False
        for _ in range(60):
            index = int(rng.integers(len(actions)))
            td["action"] = torch.tensor(index)
            out = env.step(td)["next"]
            reward, screens = 0.0, []
            for frame in range(4):
                reward += ale.act(actions[index])
                if frame >= 2:
                    screens.append(ale.getScreenRGB())
            expected = resize(np.maximum(*screens))
            np.testing.assert_array_equal(out["pixels"].numpy(), expected)
            assert out["reward"].item() == reward
            pooled_differs |= not np.array_equal(expected, resize(screens[-1]))
            td = out
        assert pooled_differs  # the max-pool shows: it is not the last screen alone

    def test_no_op_starts_are_in_range_and_seeded(self):
        def noops(env, resets=40):
            counts = []
            for _ in range(resets):
                env.reset()
                counts.append(env.base_env.noops)
            return counts

        first = noops(make_env("atari_pong", seed=7))
        assert all(0 <= n <= 30 for n in first) and len(set(first)) > 5
        assert noops(make_env("atari_pong", seed=7)) == first
        assert noops(make_env("atari_pong", seed=8)) != first
        reseeded = make_env("atari_pong", seed=8)
        reseeded.set_seed(7)
        assert noops(reseeded) == first
        # The same seed gives the same frames (the emulator is deterministic without sticky actions).
        a, b = make_env("atari_pong", seed=5), make_env("atari_pong", seed=5)
        assert torch.equal(a.reset()["pixels"], b.reset()["pixels"])

    def test_life_loss_is_not_an_episode_end_but_game_over_is(self):
        env = make_env("atari_breakout", seed=0)
        ale = env.base_env.ale
        td = env.reset()
        lives, lost = ale.lives(), 0
        assert lives == 5
        generator = torch.Generator().manual_seed(0)
        for _ in range(5000):
            td["action"] = torch.nn.functional.one_hot(torch.randint(4, (), generator=generator), 4)
            out = env.step(td)["next"]
            if ale.lives() < lives:
                lost += 1
                lives = ale.lives()
                if lives > 0:
                    assert not out["done"].item()
            if out["done"].item():
                break
            td = out
        assert lost == 5 and ale.game_over()
        assert out["terminated"].item() and not out["truncated"].item()

    @pytest.mark.parametrize("seed", [2, 0])  # the game ends on the first / the third frame of a repeat
    def test_a_game_over_inside_the_repeat_stops_it_and_observes_its_screens(self, seed):
        """Breakout to its end against the raw ALE: the frames played among the last two are pooled."""
        env = AtariEnv("breakout", seed=seed)
        ale = raw_ale("breakout")
        actions = ale.getMinimalActionSet()
        td = env.reset()
        ale.reset_game()
        for _ in range(env.noops):
            ale.act(ale_py.Action.NOOP)
        rng = np.random.default_rng(seed)
        for _ in range(5000):
            index = int(rng.integers(len(actions)))
            td["action"] = torch.tensor(index)
            out = env.step(td)["next"]
            reward, screens = 0.0, []
            for frame in range(4):
                reward += ale.act(actions[index])
                if frame >= 2 or ale.game_over():
                    screens.append(ale.getScreenRGB())
                if ale.game_over():
                    break
            expected = resize(np.maximum(*screens) if len(screens) == 2 else screens[-1])
            np.testing.assert_array_equal(out["pixels"].numpy(), expected)
            assert out["reward"].item() == reward and out["terminated"].item() == ale.game_over()
            if out["done"].item():
                break
            td = out
        assert ale.game_over() and out["terminated"].item()

    def test_time_limit_truncates(self):
        rollout = make_env("atari_pong", time_limit=40).rollout(100)
        assert rollout.shape == (10,)
        assert rollout["next", "truncated"].squeeze(-1).tolist() == [False] * 9 + [True]
        assert not rollout["next", "terminated"].any()


class TestSuite:
    def test_entry(self):
        suite = SUITES["atari"]
        assert (suite.title, suite.time_limit, suite.action_repeat) == ("Atari 100k", 108_000, 4)
        assert suite.tasks == ATARI100K_TASKS and len(ATARI100K_TASKS) == 26
        assert suite.observation_keys == ("pixels",) and not suite.extras
        assert RunEnvSettings(task="atari_pong").time_limit == 108_000
        assert RunEnvSettings(task="atari_pong").action_repeat == 4

    def test_names_are_claimed_by_atari_only(self):
        assert all(suite_of(task) is SUITES["atari"] for task in ATARI100K_TASKS)
        assert suite_of("atari_space_invaders").name == "atari"  # any ROM that ships with ale-py
        for task in DMC_TASKS + METAWORLD_TASKS:
            assert not SUITES["atari"].claims(task), task
        for other in ("dmc", "dmc_subtle", "metaworld"):
            assert not any(SUITES[other].claims(task) for task in ATARI100K_TASKS), other
        for name in ("pong", "atari_nope", "atari_"):
            assert not is_atari_task(name)
            with pytest.raises(ValueError, match="is in no suite"):
                suite_of(name)

    def test_game_names(self):
        assert [atari_game(task) for task in ATARI100K_TASKS[:2]] == ["alien", "amidar"]
        with pytest.raises(ValueError, match="an Atari task is 'atari_<game>'"):
            atari_game("pong")
        assert make_env("atari_ms_pacman", time_limit=8).rollout(5).shape == (2,)


def test_a_short_training_run(tmp_path, smoke_train_config):
    """A Trainer run of a few hundred frames on Pong: one-hot actor, updates, evaluation, random baseline."""
    model = R2DreamerConfig(size="tiny", imagination_horizon=3, warmup_updates=0)
    train = smoke_train_config(
        "atari_pong",
        tmp_path,
        image_size=32,
        time_limit=200,
        frames=400,
        train_ratio=16,
        eval_every=400,
        final_episodes=2,
        random_baseline=True,
        random_episodes=3,
        log_every=200,
        checkpoint_every=10**9,
    )
    trainer = Trainer(model, train)
    summary = trainer.run()
    assert trainer.agent.nets.action_space.sizes == (6,)
    assert summary["frames"] >= 400 and summary["updates"] > 0 and summary["episodes"] > 0
    assert len(summary["final_eval"]["returns"]) == 2 and len(summary["random_baseline"]["returns"]) == 3
    assert all(np.isfinite(summary["final_eval"]["returns"]))
    evals = [json.loads(line) for line in (tmp_path / "eval.jsonl").read_text().splitlines()]
    assert evals[-1]["final"]
    assert all(torch.isfinite(p).all() for p in trainer.agent.nets.parameters())


def test_evaluation_stops_when_every_episode_has_ended():
    """Atari episodes end long before their 27,000-step limit: the evaluation rollout stops there."""
    from functools import partial

    from torchrl.envs import SerialEnv

    from torchrl_r2.training.eval import UniformRandomPolicy, evaluate

    env = SerialEnv(2, [partial(make_env, "atari_breakout", seed=seed) for seed in range(2)])
    random_policy, calls = UniformRandomPolicy(env.action_spec, 0), []

    def policy(td):
        calls.append(1)
        return random_policy(td)

    result = evaluate(policy, env, max_steps=27_000)
    env.close()
    assert len(result["returns"]) == 2 and len(calls) < 1000  # a random Breakout episode: about 200 steps
