"""The uniform random policy on Crafter: episode returns, the achievements' success rates and the Crafter score.

Episode ``i`` runs in ``make_env(task, seed=seed + i)`` (the suite's 1000-frame limit, action repeat 1)
with the actions of a :class:`~torchrl_r2.training.evaluation.UniformRandomPolicy` seeded
``seed + i``, until the player dies or the time limit truncates it: one episode per env, as the
Trainer's random baseline (which steps its envs on to the time limit and ignores what follows
each first episode; this loop stops instead). The statistics are
:func:`~torchrl_r2.training.evaluation.return_statistics` (sample std, standard error), the
rates :func:`~torchrl_r2.training.evaluation.episode_extras` of the suite's achievement flags,
and the score :func:`~torchrl_r2.envs.crafter.evaluation_crafter_score`.

Usage:
    python benchmarks/crafter_random.py --episodes 50 --out crafter_random.json
"""
from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import torch  # noqa: E402
import torchrl  # noqa: E402,F401  (torchrl before the simulators)

from torchrl_r2.envs import SUITES, make_env  # noqa: E402
from torchrl_r2.envs.crafter import ACHIEVEMENT_FLAGS, CRAFTER_ACHIEVEMENTS, evaluation_crafter_score  # noqa: E402
from torchrl_r2.training.evaluation import UniformRandomPolicy, episode_extras, return_statistics  # noqa: E402


def measure(task: str = "crafter_reward", *, episodes: int = 50, seed: int = 0) -> dict:
    """Run ``episodes`` random episodes of ``task``; returns the JSON dict."""
    extras = SUITES["crafter"].extras
    returns, lengths, deaths, unlocked = [], [], 0, {name: [] for name in CRAFTER_ACHIEVEMENTS}
    start = time.perf_counter()
    for episode in range(episodes):
        env = make_env(task, seed=seed + episode)
        policy = UniformRandomPolicy(env.action_spec, seed=seed + episode)
        rollout = env.rollout(env.base_env.max_agent_steps, policy, break_when_any_done=True)
        env.close()
        returns.append(float(rollout["next", "reward"].sum()))
        lengths.append(rollout.shape[0])
        deaths += bool(rollout["next", "terminated"].any())
        record = episode_extras(rollout.unsqueeze(0), rollout["next", "done"].reshape(1, -1), extras)
        for name in CRAFTER_ACHIEVEMENTS:
            unlocked[name] += record[f"unlocked_{name}"]
    rates = {f"{flag}_rate": sum(unlocked[name]) / episodes
             for flag, name in zip(ACHIEVEMENT_FLAGS, CRAFTER_ACHIEVEMENTS)}
    return {
        "benchmark": "crafter_random_policy",
        "task": task,
        "seeds": [seed, seed + episodes - 1],
        **return_statistics(returns),
        "length_mean": sum(lengths) / episodes,
        "lengths": lengths,
        "deaths": deaths,
        "crafter_score": evaluation_crafter_score(rates),
        "achievement_rates_percent": {name: 100 * rates[f"achievement_{name}_rate"] for name in CRAFTER_ACHIEVEMENTS},
        "wall_seconds": time.perf_counter() - start,
        "torch": torch.__version__,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="crafter_reward")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="also write the JSON here")
    args = parser.parse_args()
    torch.set_num_threads(1)
    text = json.dumps(measure(args.task, episodes=args.episodes, seed=args.seed), indent=2)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
