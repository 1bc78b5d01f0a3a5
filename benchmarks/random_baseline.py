"""The uniform random policy on any task of any suite: returns, episode lengths, and the suite's extras.

Episode ``i`` runs in a fresh ``make_env(task, seed=seed + i)`` with the suite's
defaults, under a :class:`~torchrl_r2.training.eval.UniformRandomPolicy`
seeded ``seed + i``, until its first ``done`` (a terminal state, the suite's time
limit, or the simulator's own end): one episode per env, one env at a time (a
Memory Maze env holds about 0.85 GB). The statistics are
:func:`~torchrl_r2.training.eval.return_statistics` (sample std, standard
error); a suite with extras (Meta-World's ``success``, Crafter's 22 achievement
flags) also gets their rates (:func:`~torchrl_r2.training.eval.episode_extras`)
and its metrics (Crafter's score), as the Trainer's evaluation reports them.

The Trainer's own random baseline (``eval.random_baseline``) steps its envs side
by side in one ``SerialEnv`` from one action seed; this script trades that for
bounded memory, so its draws differ and its statistics agree only in distribution.

Usage:
    python benchmarks/random_baseline.py --tasks atari_pong atari_breakout --episodes 30
    python benchmarks/random_baseline.py --tasks crafter_reward --episodes 50 --out random.json
    python benchmarks/random_baseline.py --tasks memory_maze_9x9 --episodes 10
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import torch  # noqa: E402
import torchrl  # noqa: E402,F401  (torchrl before the simulators: the other order segfaults)

from torchrl_r2.envs import make_env, suite_of  # noqa: E402
from torchrl_r2.training.eval import UniformRandomPolicy, episode_extras, return_statistics  # noqa: E402

__all__ = ["measure", "random_episode"]


def random_episode(task: str, seed: int, extras: dict) -> dict:
    """One random-policy episode of ``task`` in an env and a policy both seeded ``seed``.

    Returns:
        dict: ``return`` (float), ``length`` (agent steps), ``terminated`` (bool) and the
        per-episode entries of ``extras`` (one-element lists, as :func:`episode_extras` gives).
    """
    env = make_env(task, seed=seed)
    try:
        policy = UniformRandomPolicy(env.action_spec, seed=seed)
        rollout = env.rollout(env.base_env.max_agent_steps, policy, break_when_any_done=True)
    finally:
        env.close()
    done = rollout.get(("next", "done")).reshape(1, -1)
    record = episode_extras(rollout.unsqueeze(0), done, extras)
    return {
        "return": float(rollout.get(("next", "reward")).sum()),
        "length": rollout.shape[0],
        "terminated": bool(rollout.get(("next", "terminated")).any()),
        **{name: record[name] for name in extras.values() if name in record},
    }


def measure(task: str, *, episodes: int = 10, seed: int = 0) -> dict:
    """``episodes`` random-policy episodes of ``task`` (env and actions of episode ``i`` seeded ``seed + i``).

    Returns:
        A JSON-ready dict: ``task``, ``suite``, ``seeds``, the return statistics,
        ``lengths`` and ``length_mean``, ``terminated`` (how many episodes ended in a
        terminal state), and for a suite with extras the per-episode lists, the
        ``<flag>_rate`` entries and the suite's metrics.
    """
    suite = suite_of(task)
    extras = dict(suite.extras)
    start = time.perf_counter()
    runs = [random_episode(task, seed + i, extras) for i in range(episodes)]
    lists = {name: [flag for run in runs for flag in run[name]] for name in extras.values() if name in runs[0]}
    rates = {f"{flag}_rate": sum(lists[name]) / episodes for flag, name in extras.items() if name in lists}
    metrics = suite.score(rates)
    lengths = [run["length"] for run in runs]
    return {
        "benchmark": "random_policy",
        "task": task,
        "suite": suite.name,
        "seeds": [seed, seed + episodes - 1],
        **return_statistics([run["return"] for run in runs]),
        "lengths": lengths,
        "length_mean": sum(lengths) / episodes,
        "terminated": sum(run["terminated"] for run in runs),
        **rates,
        **metrics,
        **lists,
        "wall_seconds": time.perf_counter() - start,
        "torch": torch.__version__,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", required=True, help="task names of any suite, e.g. atari_pong")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="also write the JSON list here")
    args = parser.parse_args()
    torch.set_num_threads(1)
    results = []
    for task in args.tasks:
        results.append(measure(task, episodes=args.episodes, seed=args.seed))
        print(json.dumps(results[-1]), flush=True)
    if args.out:
        with open(args.out, "w") as f:
            f.write(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
