"""The uniform random policy's episode returns on Atari games, under ``make_env`` with the suite's settings.

Each episode is a fresh ``make_env(task, seed=seed + i)`` (action repeat 4 with the
max-pool, 0-30 no-ops, no sticky actions, the minimal action set, no reward clipping,
lives unused, 108,000-frame episodes), played to its end by uniformly random one-hot
actions from a NumPy generator seeded ``seed + i``. Prints one JSON line per game:
mean, sample std (``ddof=1``) and standard error of the returns
(:func:`~torchrl_r2.training.evaluation.return_statistics`), mean episode length in
agent steps, and the wall seconds.

Usage:
    python benchmarks/random_atari.py --tasks atari_pong atari_breakout --episodes 30
    python benchmarks/random_atari.py --episodes 10           # all 26 Atari 100k games
"""
from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402
import torchrl  # noqa: E402,F401

from torchrl_r2.envs import ATARI100K_TASKS, make_env  # noqa: E402
from torchrl_r2.training.evaluation import return_statistics  # noqa: E402


def random_episode(task: str, seed: int) -> tuple[float, int]:
    """Return and length (agent steps) of one random-policy episode of ``task`` seeded ``seed``."""
    env = make_env(task, seed=seed)
    rng = np.random.default_rng(seed)
    actions = torch.eye(env.action_spec.shape[-1])
    td, total, steps = env.reset(), 0.0, 0
    while True:
        td["action"] = actions[int(rng.integers(len(actions)))]
        td = env.step(td)["next"]
        total += td["reward"].item()
        steps += 1
        if td["done"].item():
            env.close()
            return total, steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="*", default=list(ATARI100K_TASKS))
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    for task in args.tasks:
        start = time.perf_counter()
        results = [random_episode(task, args.seed + i) for i in range(args.episodes)]
        stats = return_statistics([ret for ret, _ in results])
        stats["mean_length"] = float(np.mean([length for _, length in results]))
        stats["wall_s"] = time.perf_counter() - start
        print(json.dumps({"task": task, "seed": args.seed, **stats}), flush=True)


if __name__ == "__main__":
    main()
