"""The uniform random policy on Memory Maze at the suite's defaults: mean return, std and standard error.

The Trainer's random baseline
(:func:`torchrl_r2.training.evaluation.evaluate_random_policy`), one episode at a time:
episode ``i`` in an env seeded ``seed + i`` with actions from a generator seeded
``seed + i`` (the Trainer steps all its envs together, about 1 GB of memory per Memory
Maze env here, and draws all actions from one generator), one full episode each at
the suite's defaults (64x64, one Memory Maze step per agent step, episodes
of 2000 steps or the task's own limit: 1000 for 9x9). The rollout runs for the episode's
length, ``min(2000, the task's own)`` steps (the Trainer's evaluation runs ``2000`` on 9x9,
the last 1000 of them in a second, ignored episode). Writes one JSON object per task.

Usage:
    python benchmarks/random_memorymaze.py --task memory_maze_9x9 --episodes 10 --out random_9x9.json
"""
from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import torch  # noqa: E402
import torchrl  # noqa: E402,F401  (torchrl before memory_maze / dm_control: the other order segfaults)

from torchrl_r2.envs import get_suite, make_env  # noqa: E402
from torchrl_r2.training.evaluation import evaluate_random_policy, return_statistics  # noqa: E402


# memory_maze.tasks' own time limits in steps: 250, 500, 750 and 1000 s at 4 Hz.
_OWN_EPISODE_STEPS = {"memory_maze_9x9": 1000, "memory_maze_11x11": 2000, "memory_maze_13x13": 3000,
                      "memory_maze_15x15": 4000}


def measure(task: str, episodes: int, seed: int) -> dict:
    """``episodes`` random-policy episodes of ``task`` (env ``i`` seeded ``seed + i``), with their statistics."""
    suite = get_suite("memorymaze")
    steps = min(suite.time_limit // suite.action_repeat, _OWN_EPISODE_STEPS[task])
    start = time.perf_counter()
    returns = []
    for episode in range(episodes):
        result = evaluate_random_policy(lambda env_seed: make_env(task, seed=env_seed), 1, seed + episode, steps)
        returns += result["returns"]
    wall = time.perf_counter() - start
    return {
        "benchmark": "memorymaze_random_policy",
        "task": task,
        "seed": seed,
        "time_limit": suite.time_limit,
        "action_repeat": suite.action_repeat,
        "episode_steps": steps,
        **return_statistics(returns),
        "wall_seconds": wall,
        "torch": torch.__version__,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="memory_maze_9x9")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="also write the JSON here")
    args = parser.parse_args()
    torch.set_num_threads(1)
    text = json.dumps(measure(args.task, args.episodes, args.seed), indent=2)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
