"""The pixel and the state-vector env of one task give the same rewards and done flags.

Rendering only reads the simulator, so for the same env seed and the same actions
the two observation modes of :func:`torchrl_r2.envs.make_env` step through the
same episodes. The Trainer's random baseline relies on it: the random policy ignores
observations and runs on the state env (no rendering) for a pixel run.
"""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
import torch  # noqa: E402
import torchrl  # noqa: E402,F401  (torchrl before dm_control)

from torchrl_r2.envs import make_env  # noqa: E402

FLAGS = ("done", "terminated", "truncated")


def _trace(task: str, from_pixels: bool, *, seed: int, action_repeat: int, time_limit: int, steps: int) -> dict:
    """Rewards and flags of ``steps`` seeded random actions, resetting after each episode end."""
    env = make_env(
        task, from_pixels=from_pixels, image_size=32, action_repeat=action_repeat, seed=seed, time_limit=time_limit
    )
    generator = torch.Generator().manual_seed(seed)
    trace = {key: [] for key in ("reward", "success", *FLAGS)}
    try:
        td = env.reset()
        for _ in range(steps):
            td["action"] = torch.rand(env.action_spec.shape, generator=generator) * 2 - 1
            td = env.step(td)
            for key in trace:
                if ("next", key) in td.keys(True):
                    trace[key].append(td["next", key].clone())
            td = env.reset() if td["next", "done"].item() else env.step_mdp(td)
    finally:
        env.close()
    return {key: torch.stack(values) for key, values in trace.items() if values}


@pytest.mark.parametrize(
    ("task", "action_repeat"),
    [("cartpole_swingup", 4), ("walker_walk", 2), ("cartpole_swingup_subtle", 2), ("reach-v3", 2)],
)
def test_pixels_and_state_give_the_same_rewards_and_flags(task, action_repeat):
    pytest.importorskip("metaworld" if "-" in task else "dm_control")
    # Two and a half episodes, so a reset is stepped through too.
    settings = dict(seed=1_000_003, action_repeat=action_repeat, time_limit=12 * action_repeat, steps=30)
    pixels = _trace(task, True, **settings)
    state = _trace(task, False, **settings)
    assert pixels.keys() == state.keys() and {"reward", *FLAGS} <= pixels.keys()
    assert int(pixels["done"].sum()) == 2
    assert pixels["reward"].abs().sum() > 0
    for key in pixels:
        assert torch.equal(pixels[key], state[key]), key
