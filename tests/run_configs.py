"""``train_config(**fields)``: a RunConfig from the flat setting names the tests' helpers merge.

The short runs the tests share live here too: :data:`SMOKE_RUN` (the ``smoke_train_config``
fixture's) and ``state_loop_config(run_dir, **fields)``, the short Trainer loop on cartpole's state vector
that the loop's tests (callbacks, collection modes, robustness) share, :data:`STATE_LOOP` plus
``fields``.

The helpers keep one flat dict of settings (``frames=120, eval_every=40``) that each test
updates; :data:`~torchrl_r2.training.saved_configs.FLAT_NAMES` gives each name's recipe path. A
setting without a flat name (one added after the grouped layout) is named by its field, which
one group of the recipe holds (``random_episodes`` is ``eval.random_episodes``).
"""

from __future__ import annotations

import dataclasses

from torchrl_r2.training.run_config import RunConfig
from torchrl_r2.training.saved_configs import FLAT_NAMES


def _path(name: str) -> str:
    if name in FLAT_NAMES:
        return FLAT_NAMES[name]
    default = RunConfig()
    groups = [f.name for f in dataclasses.fields(default) if dataclasses.is_dataclass(getattr(default, f.name))]
    paths = [f"{group}.{name}" for group in groups if hasattr(getattr(default, group), name)]
    if len(paths) != 1:
        raise KeyError(f"train_config: {name!r} is no flat name and a field of {len(paths)} groups {paths}")
    return paths[0]


def train_config(**fields) -> RunConfig:
    """``RunConfig.from_overrides`` of the flat ``fields`` (``frames`` is ``train.steps``, ...)."""
    return RunConfig.from_overrides({_path(name): value for name, value in fields.items()})


#: The RunConfig fields every short smoke run of the Trainer shares: one env, small batches
#: and replay, one evaluation episode, no videos, one thread, no progress bar.
SMOKE_RUN = dict(
    num_envs=1,
    steps_per_collect=10,
    batch_size=2,
    batch_length=8,
    replay_capacity=1000,
    eval_episodes=1,
    video_every=0,
    threads=1,
    progress=False,
)


#: A short Trainer loop on cartpole's state vector: two envs, five steps a collection, batches of
#: 2 x 4, a small replay, one evaluation episode, no videos, evaluations and checkpoints only where
#: a test asks, one thread, no progress bar.
STATE_LOOP = dict(
    task="cartpole_balance",
    from_pixels=False,
    time_limit=40,
    num_envs=2,
    steps_per_collect=5,
    batch_size=2,
    batch_length=4,
    train_ratio=4,
    replay_capacity=1000,
    eval_every=10**9,
    eval_episodes=1,
    video_every=0,
    checkpoint_every=10**9,
    threads=1,
    progress=False,
)


def state_loop_config(run_dir, **fields) -> RunConfig:
    """:data:`STATE_LOOP` with ``fields`` (flat names) in ``run_dir``."""
    return train_config(run_dir=str(run_dir), **{**STATE_LOOP, **fields})
