"""Tests for the DMC-Subtle tasks (torchrl_r2.envs.dmc_subtle) through make_env."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402
import torchrl  # noqa: E402,F401  (torchrl before dm_control: the other order segfaults)
from torchrl.envs.utils import check_env_specs, step_mdp  # noqa: E402

pytest.importorskip("dm_control")

from dm_control import suite  # noqa: E402
from dm_control.suite import ball_in_cup  # noqa: E402

from torchrl_r2.envs import (  # noqa: E402
    DMC_SUBTLE_TASKS,
    DMC_TASKS,
    load_subtle_env,
    make_env,
)
from torchrl_r2.envs.dmc import DMCEnv, split_dmc_task  # noqa: E402

# The unmodified suite task of each subtle task (the authors' envs/dmc_subtle.py).
BASE_TASKS = {
    "ball_in_cup_catch_subtle": ("ball_in_cup", "catch"),
    "cartpole_swingup_subtle": ("cartpole", "swingup"),
    "finger_turn_subtle": ("finger", "turn_hard"),
    "point_mass_subtle": ("point_mass", "easy"),
    "reacher_subtle": ("reacher", "hard"),
}
# (model field, element name, original size, divisor): the paper's fractions
# (Appendix app:dmc_subtle_details) and the suite's original sizes.
CHANGES = {
    "ball_in_cup_catch_subtle": [
        ("geom_size", "ball", 0.025, 12),
        ("tendon_width", "string", 0.003, 12),
    ],
    "cartpole_swingup_subtle": [("geom_size", "pole_1", 0.045, 20)],
    "finger_turn_subtle": [("site_size", "target", 0.03, 2)],
    "point_mass_subtle": [
        ("geom_size", "target", 0.015, 6),
        ("geom_size", "pointmass", 0.01, 6),
    ],
    "reacher_subtle": [("geom_size", "target", 0.015, 3)],
}
SIZE_FIELDS = ("geom_size", "site_size", "tendon_width")
# model parameters that no subtle task may change
KEPT_FIELDS = (
    "body_pos",
    "body_ipos",
    "geom_pos",
    "geom_type",
    "geom_rgba",
    "geom_matid",
    "site_pos",
    "jnt_range",
    "jnt_stiffness",
    "dof_damping",
    "dof_armature",
    "actuator_gear",
    "actuator_ctrlrange",
    "tendon_range",
    "wrap_prm",
)


def _slow_beyond(fast: list[str]) -> list:
    """All subtle tasks, those not in ``fast`` marked slow (rendering-heavy tests)."""
    return [t if t in fast else pytest.param(t, marks=pytest.mark.slow) for t in DMC_SUBTLE_TASKS]


def _pair(task: str, seed: int = 0):
    """(subtle, base) dm_control physics after one reset with the same seed."""
    subtle = make_env(task, from_pixels=False, seed=seed)
    subtle.reset()
    domain, name = BASE_TASKS[task]
    base = suite.load(domain, name, task_kwargs={"random": seed})
    base.reset()
    return subtle.base_env.physics, base.physics


class TestSubtleModels:
    @pytest.mark.parametrize("task", DMC_SUBTLE_TASKS)
    def test_sizes_are_the_stated_fractions(self, task):
        subtle, base = _pair(task)
        for field in SIZE_FIELDS:
            # (count, size components); tendon_width has a single one
            expected = getattr(base.model, field).reshape(-1, 1 if field == "tendon_width" else 3)
            expected = expected.copy()
            for changed_field, name, original, divisor in CHANGES[task]:
                if changed_field == field:
                    # "geom_size" -> the geom's id, "tendon_width" -> the tendon's
                    index = base.model.name2id(name, field.split("_")[0])
                    assert expected[index, 0] == original
                    expected[index, 0] = original / divisor
            # exact: the XML carries repr(original / divisor), the tasks the quotient
            actual = getattr(subtle.model, field).reshape(expected.shape)
            np.testing.assert_array_equal(actual, expected, err_msg=field)

    @pytest.mark.parametrize("task", DMC_SUBTLE_TASKS)
    def test_everything_else_is_kept(self, task):
        subtle, base = _pair(task)
        for count in ("nbody", "ngeom", "nsite", "njnt", "nu", "ntendon"):
            assert getattr(subtle.model, count) == getattr(base.model, count), count
        for field in KEPT_FIELDS:
            np.testing.assert_array_equal(getattr(subtle.model, field), getattr(base.model, field), err_msg=field)
        assert subtle.model.opt.timestep == base.model.opt.timestep
        assert subtle.model.opt.integrator == base.model.opt.integrator
        masses = base.model.body_mass.copy()
        if task == "ball_in_cup_catch_subtle":
            # the ball's mass comes from its density: (1/12)^3 of the original
            masses[base.model.name2id("ball", "body")] /= 12**3
        np.testing.assert_allclose(subtle.model.body_mass, masses, rtol=1e-12, atol=0)

    @pytest.mark.parametrize("task", DMC_SUBTLE_TASKS)
    def test_initial_observation_is_the_base_tasks(self, task):
        # same seed, same initial state: checks the base task (swingup, turn_hard, easy)
        domain, name = BASE_TASKS[task]
        for seed in (0, 1):
            subtle = load_subtle_env(task, random=seed).reset().observation
            base = suite.load(domain, name, task_kwargs={"random": seed}).reset().observation
            assert list(subtle) == list(base)
            if task == "ball_in_cup_catch_subtle":
                # the ball's start is resampled while it penetrates the cup, which
                # happens less for the small ball: the seeds' states differ
                continue
            if task == "finger_turn_subtle":
                # distance to the target's surface: the radius shrinks from 0.03 to 0.015
                np.testing.assert_allclose(subtle.pop("dist_to_target"), base.pop("dist_to_target") + 0.015, atol=1e-12)
            for key, value in subtle.items():
                np.testing.assert_array_equal(value, base[key], err_msg=key)

    def test_explicit_masses_stay(self):
        cartpole, _ = _pair("cartpole_swingup_subtle")
        assert cartpole.named.model.body_mass["pole_1"] == 0.1
        point_mass, _ = _pair("point_mass_subtle")
        assert point_mass.named.model.body_mass["pointmass"] == 0.3

    def test_cartpole_inertia_side_effect(self):
        # documented in the module: MuJoCo derives the capsule's inertia from its shape
        subtle, base = _pair("cartpole_swingup_subtle")
        assert base.named.model.body_inertia["pole_1", 1] == pytest.approx(0.00942, rel=1e-3)
        assert subtle.named.model.body_inertia["pole_1", 1] == pytest.approx(0.00838, rel=1e-3)

    @pytest.mark.parametrize("task", DMC_SUBTLE_TASKS)
    def test_control_timestep_and_time_limit(self, task):
        domain, name = BASE_TASKS[task]
        subtle, base = load_subtle_env(task, random=0), suite.load(domain, name)
        assert subtle.control_timestep() == base.control_timestep()
        subtle.reset()
        action = np.zeros(subtle.action_spec().shape)
        steps = 1
        while not subtle.step(action).last():
            steps += 1
        assert steps == 1000


class TestSubtleRewards:
    def test_point_mass_reward_narrows(self):
        # the suite's reward: tolerance(d, bounds=(0, r), margin=r) with the gaussian
        # sigmoid (value 0.1 at the margin), times (4 + 1) / 5 at zero control
        subtle, base = _pair("point_mass_subtle")
        distance = 0.004
        for physics in (subtle, base):
            physics.named.data.qpos[:] = [distance, 0.0]
            physics.named.data.qvel[:] = 0.0
            physics.data.ctrl[:] = 0.0
            physics.forward()
        radius = 0.015 / 6
        scale = np.sqrt(-2 * np.log(0.1))
        expected = np.exp(-0.5 * ((distance - radius) / radius * scale) ** 2)
        task = load_subtle_env("point_mass_subtle").task
        assert task.get_reward(subtle) == pytest.approx(expected, rel=1e-9)
        assert task.get_reward(base) == 1.0

    def test_reacher_reward_radius(self):
        # reward 1 inside target + finger radius: 0.005 + 0.01 (subtle) vs 0.015 + 0.01
        subtle, base = _pair("reacher_subtle")
        task = load_subtle_env("reacher_subtle").task
        for physics, inside in ((subtle, False), (base, True)):
            finger = physics.named.data.geom_xpos["finger", :2].copy()
            physics.named.model.geom_pos["target", :2] = finger + [0.02, 0.0]
            physics.forward()
            assert task.get_reward(physics) == float(inside)


class TestMakeDmcEnvSubtle:
    @pytest.mark.parametrize("task", DMC_SUBTLE_TASKS)
    def test_build_reset_step_render(self, task):
        env = make_env(task, seed=1)
        assert isinstance(env.base_env, DMCEnv) and env.base_env.camera_id == 0
        td = env.rollout(3)
        assert td["pixels"].dtype == torch.uint8
        assert td["pixels"].shape == (3, 3, 64, 64)
        assert td["next", "pixels"].shape == (3, 3, 64, 64)
        assert td["next", "reward"].dtype == torch.float32
        assert td["is_init"].squeeze(-1).tolist() == [True, False, False]

    @pytest.mark.parametrize("task", DMC_SUBTLE_TASKS)
    def test_proprio_matches_base_layout(self, task):
        domain, name = BASE_TASKS[task]
        subtle = make_env(task, from_pixels=False)
        base = make_env(f"{domain}_{name}", from_pixels=False)
        assert subtle.observation_spec == base.observation_spec
        assert subtle.action_spec == base.action_spec

    @pytest.mark.parametrize("task", _slow_beyond(["reacher_subtle"]))
    def test_seeding_reproduces_first_frames(self, task):
        def first_frames(seed: int) -> torch.Tensor:
            env = make_env(task, image_size=32, seed=seed)
            td = env.reset()
            frames = [td["pixels"]]
            for step in range(2):
                td = env.step(td.set("action", torch.full(env.action_spec.shape, 0.5 - step)))
                frames.append(td["next", "pixels"])
                td = step_mdp(td)
            return torch.stack(frames)

        torch.testing.assert_close(first_frames(3), first_frames(3), rtol=0, atol=0)
        # the tiny objects may not show: compare the seeds' initial states instead
        first_state = {seed: make_env(task, from_pixels=False, seed=seed).reset()["observation"] for seed in (3, 4)}
        assert not torch.equal(first_state[3], first_state[4])
        env = make_env(task, from_pixels=False, seed=4)
        env.set_seed(3)
        torch.testing.assert_close(env.reset()["observation"], first_state[3], rtol=0, atol=0)

    @pytest.mark.parametrize("task", ["reacher_subtle", pytest.param("finger_turn_subtle", marks=pytest.mark.slow)])
    def test_target_shows_fewer_pixels(self, task):
        # pixels that change when the target is made transparent
        def target_pixels(physics, kind: str) -> int:
            rgba = getattr(physics.model, f"{kind}_rgba")
            index = physics.model.name2id("target", kind)
            shown = physics.render(64, 64, camera_id=0).astype(int)
            alpha = rgba[index, 3]
            rgba[index, 3] = 0.0
            hidden = physics.render(64, 64, camera_id=0).astype(int)
            rgba[index, 3] = alpha
            return int((np.abs(shown - hidden).sum(-1) > 0).sum())

        kind = "geom" if task == "reacher_subtle" else "site"
        subtle, base = _pair(task)
        assert 0 < target_pixels(subtle, kind) < target_pixels(base, kind)

    def test_time_limit_in_frames_only(self):
        # beyond the suite's 1000 control steps: dm_control's own limit must be lifted
        env = make_env("cartpole_swingup_subtle", from_pixels=False, action_repeat=50, time_limit=1100)
        td = env.rollout(30, break_when_any_done=True)
        assert td.shape == (22,)
        truncated = td["next", "truncated"].squeeze(-1)
        assert truncated[-1] and not truncated[:-1].any()

    def test_check_env_specs(self):
        check_env_specs(make_env("reacher_subtle", image_size=16))


class TestSubtleNames:
    def test_task_tuple(self):
        assert isinstance(DMC_SUBTLE_TASKS, tuple)
        assert set(DMC_SUBTLE_TASKS) == set(BASE_TASKS)
        assert not set(DMC_SUBTLE_TASKS) & set(DMC_TASKS)

    def test_unknown_task_lists_all_names(self):
        with pytest.raises(ValueError, match="reacher_sutble") as info:
            make_env("reacher_sutble")
        assert all(task in str(info.value) for task in DMC_TASKS + DMC_SUBTLE_TASKS)

    def test_load_subtle_env_rejects_suite_names(self):
        with pytest.raises(ValueError, match="walker_walk") as info:
            load_subtle_env("walker_walk")
        assert all(task in str(info.value) for task in DMC_SUBTLE_TASKS)

    def test_split_dmc_task_rejects_subtle_names(self):
        with pytest.raises(ValueError, match="a dm_control suite pair\\); got 'reacher_subtle'") as info:
            split_dmc_task("reacher_subtle")
        assert "the DMC-Subtle tasks, their own suite" in str(info.value)

    def test_subtle_tasks_have_their_own_entry_and_builder(self):
        from torchrl_r2.envs import SUITES
        from torchrl_r2.envs.dmc_subtle import DMC_SUBTLE, build_dmc_subtle

        assert SUITES["dmc_subtle"] is DMC_SUBTLE and DMC_SUBTLE.build is build_dmc_subtle
        assert (DMC_SUBTLE.time_limit, DMC_SUBTLE.action_repeat) == (
            SUITES["dmc"].time_limit,
            SUITES["dmc"].action_repeat,
        )

    def test_changed_suite_xml_raises(self, monkeypatch):
        xml, assets = ball_in_cup.get_model_and_assets()
        renamed = xml.replace(b'geom name="ball"', b'geom name="sphere"')
        assert renamed != xml
        monkeypatch.setattr(ball_in_cup, "get_model_and_assets", lambda: (renamed, assets))
        with pytest.raises(RuntimeError, match=r"geom\[@name='ball'\].*found 0"):
            load_subtle_env("ball_in_cup_catch_subtle")
