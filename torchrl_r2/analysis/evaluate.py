"""Evaluate a saved policy (or a uniform random one) on fresh episodes: mean, std and every return.

The Trainer evaluates a few episodes during training; this command re-evaluates
a checkpoint with as many episodes as wanted on env seeds that training never
used, and gives the uniform random policy's return on the same task settings,
so a learning claim can be stated as two numbers measured the same way.

Usage::

    python -m torchrl_r2.analysis.evaluate runs/cartpole_swingup/... --episodes 10
    python -m torchrl_r2.analysis.evaluate --random --task cartpole_swingup --action-repeat 4

Each episode ``i`` runs in its own env seeded ``seed + i`` (default seed 100), for
the run's episode length (``time_limit / action_repeat`` agent steps), with the
policy's mode action (:func:`torchrl_r2.training.eval.evaluate`). The
random policy draws uniform actions from the action spec with its own generator
seeded ``seed`` (:class:`~torchrl_r2.training.eval.UniformRandomPolicy`);
it ignores observations, so it runs on the state vector (no rendering) unless
``--pixels`` is given: for the same env seed and actions the two give the same
rewards and done flags (``tests/envs/test_pixels_state_equivalence.py``). Results
carry the mean, the sample std (``ddof=1``) and the standard error
(:func:`~torchrl_r2.training.eval.return_statistics`).
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
import json  # noqa: E402
import logging  # noqa: E402
import math  # noqa: E402
from functools import partial  # noqa: E402
from pathlib import Path  # noqa: E402

import torchrl  # noqa: E402,F401  (torchrl before dm_control)
from torchrl.envs import SerialEnv  # noqa: E402

from torchrl_r2.envs import make_env, suite_of  # noqa: E402
from torchrl_r2.training.eval import evaluate, evaluate_random_policy, return_statistics  # noqa: E402
from torchrl_r2.training.run_env import make_run_env  # noqa: E402

__all__ = ["evaluate_run", "evaluate_random", "main"]

log = logging.getLogger(__name__)


def _summary(result: dict, **info) -> dict:
    summary = {**info, **return_statistics(result["returns"])}
    for flag in suite_of(info["task"]).extras:  # Meta-World: success_rate
        if f"{flag}_rate" in result:
            summary[f"{flag}_rate"] = result[f"{flag}_rate"]
    return summary


def evaluate_run(path: str | Path, *, episodes: int = 10, seed: int = 100, device: str = "cpu") -> dict:
    """Evaluate the newest (or the named) checkpoint of a run with its mode action.

    Args:
        path (str or Path): A run directory or a checkpoint directory.
        episodes (int, optional): Episodes, one env each. Defaults to 10.
        seed (int, optional): Env ``i`` is seeded ``seed + i``. Defaults to 100.
        device (str, optional): Policy device. Defaults to ``"cpu"``.

    Returns:
        ``{"task", "policy": "checkpoint", "path", "frames", "episodes", "return_mean",
        "return_std", "return_stderr", "returns"}`` (``"success_rate"`` too on
        Meta-World); ``frames`` is the checkpoint's frame counter.

    Examples:
        >>> import inspect
        >>> list(inspect.signature(evaluate_run).parameters)
        ['path', 'episodes', 'seed', 'device']
    """
    from torchrl_r2.analysis.runs import load_agent
    from torchrl_r2.training.checkpoint import checkpoint_order, resolve_checkpoint

    if episodes < 1:
        raise ValueError(f"episodes={episodes}: need at least 1.")
    # Resolved once: a run still training may move ``latest`` while this evaluates.
    checkpoint = resolve_checkpoint(path)
    agent, model, train = load_agent(checkpoint, device=device)
    env = SerialEnv(episodes, [partial(make_run_env, model, train, seed + i) for i in range(episodes)])
    try:
        steps = math.ceil(train.env.time_limit / train.env.action_repeat)
        result = evaluate(agent.policy, env, steps, extras=suite_of(train.env.task).extras)
    finally:
        env.close()
    order = checkpoint_order(checkpoint)  # (frames, revision) of step_<frames>[.<n>]
    frames = order[0] if order is not None else None
    return _summary(result, task=train.env.task, policy="checkpoint", path=str(checkpoint), frames=frames)


def evaluate_random(
    task: str,
    *,
    episodes: int = 10,
    seed: int = 100,
    action_repeat: int | None = None,
    time_limit: int | None = None,
    from_pixels: bool = False,
    image_size: int = 64,
) -> dict:
    """Return of the uniform random policy on ``task`` with these env settings.

    The task-name form of :func:`~torchrl_r2.training.eval.evaluate_random_policy`, which
    runs the episodes: this builds its env factory from the settings and adds the statistics.

    Args:
        task (str): Any name :func:`torchrl_r2.envs.make_env` accepts (DMC,
            DMC-Subtle, Meta-World).
        episodes (int, optional): Episodes. Defaults to 10.
        seed (int, optional): Env ``i`` is seeded ``seed + i``; the actions come
            from a generator seeded ``seed``. Defaults to 100.
        action_repeat (int, optional): Defaults to the suite's (2 for DMC and Meta-World).
        time_limit (int, optional): Episode length in frames. Defaults to the
            suite's (DMC 1000, Meta-World 500).
        from_pixels (bool, optional): Render observations (slower; the policy
            ignores them). Defaults to ``False``.
        image_size (int, optional): Frame size when rendering. Defaults to 64.

    Returns:
        ``{"task", "policy": "random", "action_repeat", "episodes", "return_mean",
        "return_std", "return_stderr", "returns"}`` (``"success_rate"`` too on Meta-World).

    Examples:
        >>> result = evaluate_random("cartpole_swingup", episodes=2, time_limit=20)
        >>> result["episodes"], len(result["returns"])
        (2, 2)
    """
    if episodes < 1:
        raise ValueError(f"episodes={episodes}: need at least 1.")
    suite = suite_of(task)
    action_repeat = suite.action_repeat if action_repeat is None else action_repeat
    time_limit = suite.time_limit if time_limit is None else time_limit

    def make(env_seed: int):
        return make_env(
            task,
            from_pixels=from_pixels,
            image_size=image_size,
            action_repeat=action_repeat,
            seed=env_seed,
            time_limit=time_limit,
        )

    # Episodes end at the env's own limit; the rollout only needs to be long enough.
    steps = math.ceil(time_limit / action_repeat)
    result = evaluate_random_policy(make, episodes, seed, steps, extras=suite.extras)
    return _summary(result, task=task, policy="random", action_repeat=action_repeat)


def _parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m torchrl_r2.analysis.evaluate",
        description="Evaluate a checkpoint (mode action) or the uniform random policy on fresh episodes.",
    )
    parser.add_argument("run", nargs="?", help="run directory or checkpoint directory")
    parser.add_argument("--random", action="store_true", help="evaluate the uniform random policy")
    parser.add_argument("--task", help="task for --random (default: the run's task)")
    parser.add_argument("--action-repeat", type=int, help="for --random (default: the run's, else the suite's)")
    parser.add_argument("--time-limit", type=int, help="for --random, frames (default: the run's, else the suite's)")
    parser.add_argument("--pixels", action="store_true", help="render observations for --random")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=100, help="env i is seeded seed + i")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--out", help="also write the result as JSON here")
    args = parser.parse_args(argv)
    if not args.random and not args.run:
        parser.error("give a run directory, or --random with --task")
    if args.random and not (args.task or args.run):
        parser.error("--random needs --task (or a run directory to copy the task settings from)")
    return args


def main(argv: list[str] | None = None) -> dict:
    """Command line; prints and returns the result dict."""
    args = _parse_args(argv)
    if args.random:
        settings = {"task": args.task, "action_repeat": None, "time_limit": None}
        if args.run:
            from torchrl_r2.analysis.runs import read_config

            env = read_config(args.run)["env"]
            settings = {key: env[key] for key in settings}
        for key in ("task", "action_repeat", "time_limit"):
            if getattr(args, key) is not None:
                settings[key] = getattr(args, key)
        result = evaluate_random(
            settings["task"],
            episodes=args.episodes,
            seed=args.seed,
            action_repeat=settings["action_repeat"],
            time_limit=settings["time_limit"],
            from_pixels=args.pixels,
        )
    else:
        result = evaluate_run(args.run, episodes=args.episodes, seed=args.seed, device=args.device)
    print(
        f"{result['task']} {result['policy']}: {result['return_mean']:.1f} +- {result['return_std']:.1f} "
        f"over {result['episodes']} episodes"
    )
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    main()
