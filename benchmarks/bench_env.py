"""DMC pixel env throughput: ``make_dmc_env`` against the raw dm_control loop.

One agent step of the raw loop is ``action_repeat`` ``env.step`` calls plus one
``physics.render(size, size, camera_id)`` (the camera ``make_dmc_env`` renders), the
least work any wrapper can do. Any ``make_dmc_env`` name works, the DMC-Subtle tasks
included (their raw loop steps :func:`~torchrl_r2.envs.load_subtle_env`). The two
are timed in the same process, interleaved A B A B, with one torch thread; the ratio
(torchrl_r2 / raw, of the per-method medians; per-round ratios are reported too) is the
figure of merit (target >= 0.9). ``--parallel K`` also times
TorchRL's ``ParallelEnv`` over K ``make_dmc_env`` workers (total agent steps/s).

Usage:
    python benchmarks/bench_env.py --steps 200 --rounds 3 --parallel 2 --out bench_env.json
    python benchmarks/bench_env.py --task reacher_subtle --steps 100 --rounds 2
"""
from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
import functools  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402
import torchrl  # noqa: E402  (torchrl before dm_control: the other order segfaults)
from torchrl.envs import ParallelEnv  # noqa: E402

from torchrl_r2.envs import DMC_SUBTLE_TASKS, load_subtle_env, make_dmc_env  # noqa: E402
from torchrl_r2.envs.dmc import split_dmc_task  # noqa: E402

_WARMUP_STEPS = 5


def _time_torchrl_r2(env, steps: int) -> float:
    """Agent steps/s of a random-action rollout (no resets within ``steps`` < 500)."""
    env.reset()
    start = time.perf_counter()
    env.rollout(steps, break_when_any_done=False)
    return steps * env.batch_size.numel() / (time.perf_counter() - start)


class _RawLoop:
    """The raw dm_control agent step: ``action_repeat`` physics steps and one render."""

    def __init__(self, task: str, size: int, action_repeat: int, seed: int, camera_id: int):
        from dm_control import suite

        if task in DMC_SUBTLE_TASKS:
            self.env = load_subtle_env(task, random=seed)
        else:
            domain, name = split_dmc_task(task)
            self.env = suite.load(domain, name, task_kwargs={"random": seed})
        self.size = size
        self.camera_id = camera_id
        self.action_repeat = action_repeat
        spec = self.env.action_spec()
        self.rng = np.random.default_rng(seed)
        self.low, self.high, self.shape = spec.minimum, spec.maximum, spec.shape

    def run(self, steps: int) -> float:
        self.env.reset()
        start = time.perf_counter()
        for _ in range(steps):
            action = self.rng.uniform(self.low, self.high, self.shape)
            for _ in range(self.action_repeat):
                self.env.step(action)
            self.env.physics.render(self.size, self.size, camera_id=self.camera_id)
        return steps / (time.perf_counter() - start)


def measure(
    task: str = "walker_walk",
    *,
    steps: int = 200,
    rounds: int = 3,
    image_size: int = 64,
    action_repeat: int = 2,
    parallel: int = 0,
) -> dict:
    """Times ``make_dmc_env(task)`` and the raw loop, interleaved; returns the JSON dict."""
    env = make_dmc_env(task, image_size=image_size, action_repeat=action_repeat)
    raw = _RawLoop(task, image_size, action_repeat, seed=0, camera_id=env.base_env.camera_id)
    _time_torchrl_r2(env, _WARMUP_STEPS)
    raw.run(_WARMUP_STEPS)
    measured = []
    for _ in range(rounds):
        speeds = {"torchrl_r2": _time_torchrl_r2(env, steps), "raw": raw.run(steps)}
        measured.append({**speeds, "ratio": speeds["torchrl_r2"] / speeds["raw"]})
    result = {
        "benchmark": "dmc_pixel_env_throughput",
        "unit": "agent_steps_per_s",
        "task": task,
        "image_size": image_size,
        "action_repeat": action_repeat,
        "camera_id": env.base_env.camera_id,
        "steps_per_measurement": steps,
        "rounds": measured,
        "torchrl_r2": statistics.median(r["torchrl_r2"] for r in measured),
        "raw": statistics.median(r["raw"] for r in measured),
    }
    result["ratio"] = result["torchrl_r2"] / result["raw"]
    result["ratio_median_of_rounds"] = statistics.median(r["ratio"] for r in measured)
    if parallel > 0:
        workers = ParallelEnv(
            parallel,
            [
                functools.partial(
                    make_dmc_env,
                    task,
                    image_size=image_size,
                    action_repeat=action_repeat,
                    seed=seed,
                )
                for seed in range(parallel)
            ],
        )
        _time_torchrl_r2(workers, _WARMUP_STEPS)
        result["parallel"] = {
            "workers": parallel,
            "total_agent_steps_per_s": _time_torchrl_r2(workers, steps),
        }
        result["parallel"]["ratio_to_raw_single"] = (
            result["parallel"]["total_agent_steps_per_s"] / result["raw"]
        )
        workers.close()
    result["env"] = {
        "torch": torch.__version__,
        "torchrl": torchrl.__version__,
        "torch_threads": torch.get_num_threads(),
        "cpus": os.cpu_count(),
        "machine": platform.machine(),
        "mujoco_gl": os.environ["MUJOCO_GL"],
        "load_average_after": list(os.getloadavg()),
    }
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="walker_walk", help="a make_dmc_env name")
    parser.add_argument("--steps", type=int, default=200, help="agent steps per measurement")
    parser.add_argument("--rounds", type=int, default=3, help="A B rounds (interleaved)")
    parser.add_argument("--image-size", type=int, default=64)
    parser.add_argument("--action-repeat", type=int, default=2)
    parser.add_argument("--parallel", type=int, default=0, help="ParallelEnv workers (0: skip)")
    parser.add_argument("--out", default=None, help="also write the JSON here")
    args = parser.parse_args()
    torch.set_num_threads(1)
    result = measure(
        args.task,
        steps=args.steps,
        rounds=args.rounds,
        image_size=args.image_size,
        action_repeat=args.action_repeat,
        parallel=args.parallel,
    )
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
