"""The suite table (SUITES, make_env's dispatch, the defaults RunConfig takes), ActionRepeatEnv and OneHotActions."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402
import torch  # noqa: E402
import torchrl  # noqa: E402,F401  (torchrl before dm_control)
from tensordict import TensorDict  # noqa: E402
from torchrl.data import Bounded, Categorical, Composite, MultiCategorical, OneHot  # noqa: E402
from torchrl.envs import InitTracker, TransformedEnv  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

pytest.importorskip("dm_control")

from torchrl_r2.envs import (  # noqa: E402
    DMC_SUBTLE_TASKS,
    DMC_TASKS,
    METAWORLD_TASKS,
    SUITES,
    ActionRepeatEnv,
    EnvSettings,
    FrameStep,
    OneHotActions,
    Suite,
    make_env,
    one_hot_actions,
    register_suite,
    suite_of,
)
from torchrl_r2.envs.dmc import DMCEnv  # noqa: E402
from torchrl_r2.training import RunConfig, RunEnvSettings  # noqa: E402
from torchrl_r2.training.eval import evaluate_random_policy  # noqa: E402


def _no_env(task, settings):
    raise AssertionError("this entry builds nothing")


class Scripted(ActionRepeatEnv):
    """Frame ``i`` (from 1) gives reward ``i``, flag ``i in flagged``, and ends the episode at ``end``."""

    def __init__(self, *, end=None, truncate_at=None, flagged=(), index_actions=False, **settings):
        settings = {
            "from_pixels": False,
            "image_size": 8,
            "action_repeat": 3,
            "time_limit": 30,
            "device": "cpu",
            **settings,
        }
        super().__init__(**settings)
        self.end, self.truncate_at, self.flagged = end, truncate_at, set(flagged)
        spec = Categorical(4, dtype=torch.int64) if index_actions else Bounded(-1.0, 1.0, shape=(2,))
        self._make_specs(spec, state_dim=1, flag_keys=("hit",))
        self.frame, self.actions, self.observed = 0, [], 0

    def seed_env(self, seed):
        pass

    def _reset_frame(self):
        self.frame = 0

    def _prepare_action(self, action):
        return action * 10  # once per agent step

    def _frame_step(self, action):
        self.frame += 1
        self.actions.append(action)
        return FrameStep(
            float(self.frame),
            self.frame == self.end,
            self.frame == self.truncate_at,
            {"hit": self.frame in self.flagged},
        )

    def _observe(self):
        self.observed += 1
        if self.from_pixels:
            return torch.full((3, self.image_size, self.image_size), self.frame, dtype=torch.uint8)
        return torch.tensor([float(self.frame)])


class TestActionRepeatEnv:
    def test_repeats_sums_and_observes_once(self):
        env = Scripted()
        check_env_specs(env)
        env = Scripted()
        rollout = env.rollout(2)
        assert rollout["next", "reward"].squeeze(-1).tolist() == [1 + 2 + 3, 4 + 5 + 6]
        assert rollout["next", "observation"].squeeze(-1).tolist() == [3.0, 6.0]
        assert env.observed == 3  # the reset, then one per agent step
        # The action is converted once per agent step and applied on each frame.
        assert len(env.actions) == 6 and all((a == env.actions[0]).all() for a in env.actions[:3])

    def test_flags_are_or_ed_over_the_frames(self):
        env = Scripted(flagged={2, 7})
        td = env.reset()
        assert not td["hit"].item()
        rollout = env.rollout(3)
        assert rollout["next", "hit"].squeeze(-1).tolist() == [True, False, True]

    def test_termination_stops_the_repeat(self):
        rollout = Scripted(end=5).rollout(10)
        assert rollout["next", "reward"].squeeze(-1).tolist() == [6.0, 4.0 + 5.0]
        assert rollout["next", "terminated"][-1].item() and not rollout["next", "truncated"].any()

    def test_simulator_truncation_and_time_limit(self):
        rollout = Scripted(truncate_at=4).rollout(10)
        assert rollout.shape == (2,) and rollout["next", "truncated"][-1].item()
        assert not rollout["next", "terminated"].any()
        limited = Scripted(time_limit=7).rollout(10)  # 7 // 3 = 2 agent steps
        assert limited.shape == (2,) and limited["next", "truncated"].squeeze(-1).tolist() == [False, True]

    def test_pixels(self):
        env = Scripted(from_pixels=True)
        td = env.rand_step(env.reset())
        assert td["pixels"].dtype == torch.uint8 and td["next", "pixels"].shape == (3, 8, 8)
        assert "observation" not in td.keys()

    def test_dmc_and_metaworld_envs_share_the_loop(self):
        assert issubclass(DMCEnv, ActionRepeatEnv)
        assert DMCEnv._step is ActionRepeatEnv._step
        metaworld = pytest.importorskip("torchrl_r2.envs.metaworld")
        assert metaworld.MetaWorldEnv._step is ActionRepeatEnv._step

    def test_bad_settings(self):
        with pytest.raises(ValueError, match="time_limit must be an int >= action_repeat"):
            Scripted(time_limit=2)


class TestSuiteTable:
    def test_builtin_entries(self):
        assert list(SUITES)[:3] == ["dmc", "dmc_subtle", "metaworld"]
        assert {"atari", "crafter", "memorymaze"} <= set(SUITES)  # their entries: tests/envs/test_<suite>.py
        paper = [SUITES[name] for name in ("dmc", "dmc_subtle", "metaworld")]
        assert SUITES["dmc"].tasks == DMC_TASKS and SUITES["dmc_subtle"].tasks == DMC_SUBTLE_TASKS
        assert SUITES["metaworld"].tasks == METAWORLD_TASKS
        assert (SUITES["dmc"].time_limit, SUITES["metaworld"].time_limit) == (1000, 500)
        assert all(suite.action_repeat == 2 for suite in paper)
        assert all(suite.observation_keys == ("pixels", "observation") for suite in paper)
        assert dict(SUITES["metaworld"].extras) == {"success": "successes"} and not SUITES["dmc"].extras

    @pytest.mark.parametrize(
        "task, suite",
        [
            ("walker_walk", "dmc"),
            ("point_mass_easy", "dmc"),
            ("reacher_subtle", "dmc_subtle"),
            ("assembly", "metaworld"),
            ("door-open-v3", "metaworld"),
        ],
    )
    def test_each_name_has_one_suite(self, task, suite):
        assert suite_of(task).name == suite

    def test_no_listed_task_is_claimed_twice(self):
        for suite in SUITES.values():
            for task in suite.tasks:
                assert suite_of(task) is suite, task

    def test_unknown_task_lists_the_suites_and_the_closest_names(self):
        with pytest.raises(ValueError) as info:
            suite_of("walker_wlak")
        message = str(info.value)
        assert "did you mean 'walker_walk'" in message
        for suite in SUITES.values():
            assert f"a {suite.title} task" in message
            assert all(task in message for task in suite.tasks)

    def test_make_env_dispatches_with_the_suite_defaults(self):
        env = make_env("cartpole_balance", from_pixels=False)
        assert isinstance(env.base_env, DMCEnv)
        assert env.base_env.max_agent_steps == 500 and env.base_env.action_repeat == 2
        assert make_env("cartpole_balance", from_pixels=False, action_repeat=4).base_env.action_repeat == 4

    def test_train_config_takes_the_suite_defaults(self):
        train = RunConfig(env=RunEnvSettings(task="reacher_subtle"))
        assert (train.env.time_limit, train.env.action_repeat) == (1000, 2)
        assert RunConfig(env=RunEnvSettings(task="walker_walk", action_repeat=4, time_limit=200)).env.action_repeat == 4
        with pytest.raises(ValueError, match="task 'walker_wlak' is in no suite"):
            RunConfig(env=RunEnvSettings(task="walker_wlak"))

    def test_register_a_suite(self):
        def build(task, settings):
            scripted = Scripted(
                from_pixels=settings.from_pixels,
                image_size=settings.image_size,
                action_repeat=settings.action_repeat,
                time_limit=settings.time_limit,
                device=settings.device,
                index_actions=task == "scripted_index",
                flagged={2},
            )
            return TransformedEnv(scripted, InitTracker())

        suite = register_suite(
            Suite(
                name="scripted",
                title="Scripted",
                build=build,
                time_limit=12,
                action_repeat=3,
                accepts=lambda task: task.startswith("scripted"),
                extras={"hit": "hits"},
                observation_keys=("pixels", "observation"),
            )
        )
        try:
            assert SUITES.get("scripted") is suite and suite_of("scripted_a") is suite
            env = make_env("scripted_a", from_pixels=False)
            assert env.base_env.max_agent_steps == 4
            train = RunConfig(env=RunEnvSettings(task="scripted_a", from_pixels=False))
            assert (train.env.time_limit, train.env.action_repeat) == (12, 3)
            # The suite's extras are scored per episode: frame 2 is flagged in every episode.
            result = evaluate_random_policy(
                lambda seed: make_env("scripted_a", from_pixels=False, seed=seed), 2, 0, 4, extras=suite.extras
            )
            assert result["hits"] == [True, True] and result["hit_rate"] == 1.0
            # Index actions arrive one-hot.
            assert isinstance(make_env("scripted_index").action_spec, OneHot)
            with pytest.raises(ValueError, match="already registered"):
                register_suite(suite)
        finally:
            SUITES.unregister("scripted")
        assert "scripted" not in SUITES

    def test_overlapping_suites_are_an_error(self):
        register_suite(
            Suite(
                name="greedy", title="Greedy", build=_no_env, time_limit=10, action_repeat=1, accepts=lambda task: True
            )
        )
        try:
            with pytest.raises(ValueError, match=r"claimed by more than one suite: \['dmc', 'greedy'\]"):
                suite_of("walker_walk")
        finally:
            SUITES.unregister("greedy")

    def test_pixels_only_suite_refuses_state_vectors(self):
        register_suite(
            Suite(name="frames", title="Frames", build=_no_env, time_limit=10, action_repeat=1, tasks=("frames_only",))
        )
        try:
            with pytest.raises(ValueError, match=r"Frames \('frames_only'\) has no state vector"):
                make_env("frames_only", from_pixels=False)
        finally:
            SUITES.unregister("frames")

    def test_shadow_size_only_for_suites_with_a_shadow_map(self):
        built = []
        register_suite(
            Suite(
                name="shaded",
                title="Shaded",
                build=lambda task, settings: built.append(settings),
                time_limit=10,
                action_repeat=1,
                tasks=("shaded_task",),
                shadow_map=True,
            )
        )
        register_suite(
            Suite(
                name="flat",
                title="Flat",
                time_limit=10,
                action_repeat=1,
                tasks=("flat_task",),
                build=lambda task, settings: Scripted(from_pixels=False, time_limit=10),
            )
        )
        try:
            with pytest.raises(ValueError, match=r"Flat \('flat_task'\) has none") as info:
                make_env("flat_task", shadow_size=512)
            assert "DeepMind Control" in str(info.value) and "Shaded" in str(info.value)
            assert isinstance(make_env("flat_task"), Scripted)  # None: nothing to apply
            with pytest.raises(ValueError, match="shadow_size must be >= 1"):
                make_env("shaded_task", shadow_size=0)
            with pytest.raises(ValueError, match="shadow_size"):
                SUITES["shaded"].make("shaded_task", EnvSettings(shadow_size=-3))
            assert not built
        finally:
            SUITES.unregister("shaded")
            SUITES.unregister("flat")
        assert {name for name, suite in SUITES.items() if suite.shadow_map} == {"dmc", "dmc_subtle", "metaworld"}

    @pytest.mark.parametrize(
        "fields, error, match",
        [
            ({"name": ""}, ValueError, "non-empty str name"),
            ({"time_limit": 0}, ValueError, "time_limit must be a positive int"),
            ({"action_repeat": 1.5}, ValueError, "action_repeat must be a positive int"),
            ({"observation_keys": ("rgb",)}, ValueError, "observation_keys must be a non-empty subset"),
            ({"build": "make_env"}, TypeError, "build must be callable"),
            ({"metrics": {"score": 1.0}}, TypeError, r"metrics\['score'\] must be callable"),
        ],
    )
    def test_bad_entries(self, fields, error, match):
        entry = {"name": "bad", "title": "Bad", "build": _no_env, "time_limit": 10, "action_repeat": 1, **fields}
        with pytest.raises(error, match=match):
            register_suite(Suite(**entry))
        assert "bad" not in SUITES


class TestOneHotActions:
    def test_categorical_and_multi_categorical(self):
        for spec, one_hot, index in (
            (Categorical(4), torch.tensor([0.0, 0.0, 0.0, 1.0]), torch.tensor(3)),
            (MultiCategorical([2, 3]), torch.tensor([0.0, 1.0, 0.0, 1.0, 0.0]), torch.tensor([1, 1])),
        ):
            transform = OneHotActions()
            out = transform.transform_action_spec(Composite(action=spec))["action"]
            assert out.shape == (one_hot.numel(),) and out.dtype == torch.bool
            assert torch.equal(transform.inv(TensorDict(action=one_hot))["action"], index)

    def test_refuses_other_specs(self):
        with pytest.raises(TypeError, match="action spec at 'action' is OneHot"):
            OneHotActions().transform_action_spec(Composite(action=OneHot(3)))

    def test_envs_with_one_hot_or_continuous_actions_are_left_alone(self):
        env = Scripted()
        assert one_hot_actions(env) is env

    def test_env_steps_with_indices(self):
        base = Scripted(index_actions=True)
        env = one_hot_actions(base)
        check_env_specs(env)
        td = env.reset()
        td["action"] = torch.tensor([0.0, 0.0, 1.0, 0.0])
        env.step(td)
        assert base.actions[-1] == 20  # index 2, scaled by _prepare_action
