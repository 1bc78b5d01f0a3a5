from __future__ import annotations

import logging
import os
from functools import partial

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Categorical, Composite, Unbounded
from torchrl.envs import EnvBase, InitTracker, SerialEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_r2.envs import FAULT_KEY, FaultTolerantEnv

os.environ.setdefault("MUJOCO_GL", "egl")


class _Scripted(EnvBase):
    """Observation = steps taken by all builds together; raises on the listed global steps."""

    def __init__(self, world: dict):
        super().__init__(batch_size=())
        self.world = world
        world["builds"] += 1
        self.observation_spec = Composite(observation=Unbounded((1,)))
        self.action_spec = Unbounded((1,))
        self.reward_spec = Unbounded((1,))
        flag = Categorical(2, (1,), dtype=torch.bool)
        self.done_spec = Composite(done=flag, terminated=flag.clone(), truncated=flag.clone())

    def _out(self, **extra):
        zeros = torch.zeros(1, dtype=torch.bool)
        return TensorDict(
            {
                "observation": torch.tensor([float(self.world["steps"])]),
                "done": zeros,
                "terminated": zeros,
                "truncated": zeros.clone(),
                **extra,
            },
            [],
        )

    def _reset(self, tensordict=None, **kwargs):
        if self.world["steps"] in self.world.pop("fail_reset_at", ()):
            raise OSError("renderer lost")
        return self._out()

    def _step(self, tensordict):
        self.world["steps"] += 1
        if self.world["steps"] in self.world["fail_at"]:
            raise RuntimeError(f"crash at step {self.world['steps']}")
        return self._out(reward=torch.ones(1))

    def _set_seed(self, seed):
        pass


def _wrapped(world, **kwargs):
    return FaultTolerantEnv(lambda: TransformedEnv(_Scripted(world), InitTracker()), **kwargs)


class TestFaultTolerantEnv:
    def test_specs_and_normal_steps(self):
        world = {"steps": 0, "builds": 0, "fail_at": ()}
        env = _wrapped(world)
        check_env_specs(env)
        rollout = env.rollout(5)
        assert not rollout["next", FAULT_KEY].any() and env.faults == 0 and world["builds"] == 1

    def test_a_failed_step_ends_the_episode_as_truncated(self, caplog):
        world = {"steps": 0, "builds": 0, "fail_at": (3,)}
        env = _wrapped(world)
        with caplog.at_level(logging.WARNING, logger="torchrl_r2.envs.faults"):
            rollout = env.rollout(6, break_when_any_done=False)
        nxt = rollout["next"]
        # Step 3 failed: the last good observation again, reward 0, truncated; then a reset.
        assert nxt[FAULT_KEY].squeeze(-1).tolist() == [False, False, True, False, False, False]
        assert nxt["observation"][:3].squeeze(-1).tolist() == [1.0, 2.0, 2.0]
        assert nxt["reward"].squeeze(-1).tolist() == [1, 1, 0, 1, 1, 1]
        assert nxt["truncated"][2].item() and nxt["done"][2].item() and not nxt["terminated"][2].item()
        assert not nxt["is_init"].any() and rollout["is_init"][3].item()
        assert env.faults == 1 and world["builds"] == 2
        assert "env failure during step (RuntimeError: crash at step 3)" in caplog.text

    def test_failed_resets_are_retried_and_persistent_failures_raise(self):
        world = {"steps": 0, "builds": 0, "fail_at": (), "fail_reset_at": (0,)}
        env = _wrapped(world)
        env.reset()
        assert env.faults == 1 and world["builds"] == 2
        world = {"steps": 0, "builds": 0, "fail_at": range(2, 100)}
        env = _wrapped(world, max_consecutive_faults=3)
        with pytest.raises(RuntimeError, match=r"the env failed 3 times in a row \(max_consecutive_faults=3\)") as info:
            env.rollout(20, break_when_any_done=False)
        assert isinstance(info.value.__cause__, RuntimeError) and "crash at step" in str(info.value.__cause__)

    def test_inside_a_serial_env(self):
        world = {"steps": 0, "builds": 0, "fail_at": (4,)}
        env = SerialEnv(2, [partial(_wrapped, world)] * 2)
        rollout = env.rollout(5, break_when_any_done=False)
        assert rollout["next", FAULT_KEY].sum() == 1 and rollout.shape == (2, 5)

    def test_arguments(self):
        world = {"steps": 0, "builds": 0, "fail_at": ()}
        with pytest.raises(ValueError, match="max_consecutive_faults must be >= 1, got 0"):
            _wrapped(world, max_consecutive_faults=0)
        with pytest.raises(ValueError, match=r"wraps one env \(batch_size \(\)\); got batch_size \(2,\)"):
            FaultTolerantEnv(lambda: SerialEnv(2, [partial(_Scripted, world)] * 2))

    def test_mujoco_physics_error(self):
        pytest.importorskip("dm_control")
        from torchrl_r2.envs import make_env

        env = FaultTolerantEnv(lambda: make_env("cartpole_balance", from_pixels=False, time_limit=40))
        td = env.rand_step(env.reset())
        broken = env.env
        # Unstable physics: MuJoCo flags the NaN velocity and dm_control raises PhysicsError.
        broken.base_env.physics.data.qvel[:] = float("nan")
        td = env.rand_step(td["next"].clone())
        assert td["next", FAULT_KEY].item() and td["next", "truncated"].item()
        torch.testing.assert_close(td["next", "observation"], td["observation"])
        assert env.env is not broken and env.faults == 1
        td = env.rand_step(env.reset())
        assert torch.isfinite(td["next", "observation"]).all() and not td["next", FAULT_KEY].item()
