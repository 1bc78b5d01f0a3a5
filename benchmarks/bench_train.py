"""End-to-end training throughput: frames/s of the whole loop against its env-only and learner-only rates.

One case is a ``Trainer`` run (collect, frame rows into replay, updates at the
train ratio, evaluations on their schedule) with one collection mode
(``train.collection``), env backend (``env.backend``) and env count. In the same
process and the same minutes it measures what the loop is made of:

- **env-only**: the same collection (same envs, backend and mode, the same
  policy acting) with no learner, frames/s (frame rows stored, as in the loop);
- **learner-only**: the same learner on batches from that replay, updates/s,
  turned into frames/s with the loop's frames per update (the train ratio);
- **evaluation**: the seconds of one periodic evaluation, times the loop's count
  (zero with ``--eval-background``: they run in their own process).

The loop's expected time is then ``F / env + U / learner + evals`` in sync mode
(collection and updates take turns) and ``max(F / env, U / learner) + evals`` in
async mode (they overlap). ``efficiency = expected / measured``; ``overhead =
1 - efficiency`` is the share of wall time spent in neither (the loop's own work:
batching, frame rows, replay writes, sampling, logging, waiting). The issue's
target is ``overhead <= 5 %``. The loop is timed from its first stored batch
(start-up, env construction and the evaluation at frame 0 are outside it) to
its last one (the final evaluation and the last checkpoint are outside too);
the env-only rate is timed the same way. Wall-clock seconds throughout: on a shared
machine, compare cases measured in one run.

Usage:
    python benchmarks/bench_train.py                          # tiny, pixels, sync, serial, 1 env
    python benchmarks/bench_train.py --cases sync:serial:1,async:serial:1,sync:parallel:2,async:parallel:2
    python benchmarks/bench_train.py --action-repeat 4 --batch 16 --length 32 --train-ratio 128 \
        --steps-per-collect 16 --frames 800 --cases sync:serial:1,async:serial:1   # the cpu_demo's loop
    python benchmarks/bench_train.py --size 12M --device cuda --cases async:parallel:16 --frames 20000
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from pathlib import Path  # noqa: E402

import torch  # noqa: E402
import torchrl  # noqa: E402,F401  (torchrl before dm_control)

from torchrl_r2 import MODEL_SIZES, R2DreamerConfig  # noqa: E402
from torchrl_r2.training import RunConfig, Trainer  # noqa: E402
from torchrl_r2.training.frames import learner_batch  # noqa: E402
from torchrl_r2.training.replay import sample_rows  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_update import machine_info  # noqa: E402

__all__ = ["Case", "expected_seconds", "measure", "parse_cases", "main"]

#: Collection modes and env backends a case may name.
COLLECTIONS, BACKENDS = ("sync", "async"), ("serial", "parallel")


@dataclasses.dataclass(frozen=True)
class Case:
    """One loop configuration: ``collection:backend:num_envs``.

    Examples:
        >>> parse_cases("sync:serial:1,async:parallel:4")  # doctest: +NORMALIZE_WHITESPACE
        [Case(collection='sync', backend='serial', num_envs=1),
            Case(collection='async', backend='parallel', num_envs=4)]
    """

    collection: str
    backend: str
    num_envs: int

    @property
    def name(self) -> str:
        return f"{self.collection}:{self.backend}:{self.num_envs}"


def parse_cases(text: str) -> list[Case]:
    """``"sync:serial:1,async:parallel:4"`` -> cases; a bad entry raises ``ValueError`` naming it."""
    cases = []
    for entry in text.split(","):
        parts = entry.strip().split(":")
        if len(parts) != 3 or parts[0] not in COLLECTIONS or parts[1] not in BACKENDS or not parts[2].isdigit():
            raise ValueError(
                f"case {entry!r} must read collection:backend:num_envs with collection in {COLLECTIONS} "
                f"and backend in {BACKENDS}, e.g. 'sync:serial:1'."
            )
        cases.append(Case(parts[0], parts[1], int(parts[2])))
    return cases


def expected_seconds(collection: str, env_seconds: float, learner_seconds: float, eval_seconds: float) -> float:
    """The loop's time if it cost nothing of its own: turns (sync) or overlap (async), plus evaluations.

    Examples:
        >>> expected_seconds("sync", 2.0, 3.0, 1.0), expected_seconds("async", 2.0, 3.0, 1.0)
        (6.0, 4.0)
    """
    if collection == "sync":
        return env_seconds + learner_seconds + eval_seconds
    return max(env_seconds, learner_seconds) + eval_seconds


class _LoopClock:
    """When a Trainer's loop starts (its first batch stored) and ends (its last step, before the final evaluation).

    It subscribes to the loop's public callbacks (``Trainer.add_callback``): the
    loop starts at the first ``"collect"`` event and ends at the latest ``"collect"``
    or ``"update"`` event, after which the final evaluation runs.
    """

    def __init__(self, trainer: Trainer):
        self.start: float | None = None
        self.start_frames = 0
        self.end: float | None = None
        trainer.add_callback("collect", self._collected)
        trainer.add_callback("update", self._stepped)

    def _collected(self, info) -> None:
        if self.start is None:  # start-up (env construction, the first batch) is not the loop's
            self.start, self.start_frames = time.perf_counter(), info.frames
        self.end = time.perf_counter()

    def _stepped(self, info) -> None:
        self.end = time.perf_counter()


def _train_config(args: argparse.Namespace, case: Case, run_dir: Path) -> RunConfig:
    return RunConfig.from_overrides(
        {
            "env.task": args.task,
            "env.from_pixels": not args.proprio,
            "env.num_envs": case.num_envs,
            "env.action_repeat": args.action_repeat,
            "env.backend": case.backend,
            "train.steps": args.frames,
            "train.steps_per_collect": args.steps_per_collect,
            "train.batch_size": args.batch,
            "train.batch_length": args.length,
            "train.train_ratio": args.train_ratio,
            "train.replay_capacity": max(args.frames, case.num_envs * (args.length + 1)) + 1000,
            "train.replay_device": args.replay_device,
            "train.collection": case.collection,
            "eval.every": args.eval_every or 10 * args.frames,
            "eval.episodes": args.eval_episodes,
            "eval.final_episodes": 1,
            "eval.background": args.eval_background,
            "eval.video_every": 0,
            "checkpoint.every": 10 * args.frames,
            "logger.backend": "none",
            "progress": False,
            "threads": args.threads,
            "device": args.device,
            "seed": args.seed,
            "run_dir": str(run_dir),
        }
    )


def _env_only(trainer: Trainer, frames: int) -> float:
    """Frames/s of the trainer's collection and policy with no updates, rows stored, after the first batch."""
    collection = trainer.make_collection()
    start = first = None
    try:
        for data in collection:
            trainer.store(data)
            if start is None:
                start, first = time.perf_counter(), trainer.counters.frames
            elif trainer.counters.frames >= frames:
                break
    finally:
        collection.shutdown()
    return (trainer.counters.frames - first) / (time.perf_counter() - start)


def _learner_only(trainer: Trainer, updates: int) -> float:
    """Seconds per update on batches sampled from the trainer's replay (one untimed update first)."""
    config = trainer.config
    seconds = []
    for step in range(updates + 1):
        start = time.perf_counter()
        rows, _ = sample_rows(trainer.buffer, config.train.batch_size, config.train.batch_length + 1)
        batch = learner_batch(rows, trainer.observation_key, config.train.episode_starts).to(config.device)
        trainer.agent.update(batch)
        if torch.device(config.device).type == "cuda":
            torch.cuda.synchronize()
        if step:
            seconds.append(time.perf_counter() - start)
    return sum(seconds) / len(seconds)


def measure(args: argparse.Namespace, case: Case) -> dict:
    """Time one case's loop and its parts; see the module docstring.

    Returns:
        ``{"case", "frames", "updates", "evaluations", "loop_seconds", "loop_fps",
        "env_fps", "learner_fps", "updates_per_second", "eval_seconds",
        "expected_seconds", "efficiency", "overhead", "learner_busy"}``
        (``learner_busy``: the loop's updates at the learner-only rate over its wall
        time, the share of the run the learner is busy).
    """
    model = R2DreamerConfig(size=args.size)
    with tempfile.TemporaryDirectory(prefix="bench_train_") as root:
        trainer = Trainer(model, _train_config(args, case, Path(root) / "loop"))
        clock = _LoopClock(trainer)
        trainer.run()
        loop_seconds = clock.end - clock.start
        # Frames and updates of the timed loop: training starts after the first batch.
        frames, updates = trainer.frames - clock.start_frames, trainer.updates
        evaluations = sum(1 for entry in trainer.history if entry["frames"] > 0 and not entry.get("final"))

        parts = Trainer(model, _train_config(args, case, Path(root) / "parts"))
        try:
            env_fps = _env_only(parts, trainer.frames)
            update_seconds = _learner_only(parts, min(max(updates, 1), args.learner_updates))
            eval_seconds = 0.0
            if evaluations and not args.eval_background:
                begin = time.perf_counter()
                parts.evaluator.evaluate(0)
                eval_seconds = time.perf_counter() - begin
        finally:
            parts.evaluator.close()
    frames_per_update = trainer.frames / max(updates, 1)  # the train ratio over the whole run
    expected = expected_seconds(case.collection, frames / env_fps, updates * update_seconds, evaluations * eval_seconds)
    return {
        "case": case.name,
        "frames": frames,
        "updates": updates,
        "evaluations": evaluations,
        "loop_seconds": loop_seconds,
        "loop_fps": frames / loop_seconds,
        "env_fps": env_fps,
        "learner_fps": frames_per_update / update_seconds,
        "updates_per_second": 1.0 / update_seconds,
        "eval_seconds": eval_seconds,
        "expected_seconds": expected,
        "efficiency": expected / loop_seconds,
        "overhead": 1.0 - expected / loop_seconds,
        "learner_busy": updates * update_seconds / loop_seconds,
    }


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", default="sync:serial:1", help="collection:backend:num_envs, comma-separated")
    parser.add_argument("--task", default="cartpole_swingup")
    parser.add_argument("--proprio", action="store_true", help="state vectors instead of pixels")
    parser.add_argument("--size", default="tiny", choices=sorted(MODEL_SIZES))
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--action-repeat", type=int, default=None, help="default: the suite's (2 on DMC)")
    parser.add_argument("--steps-per-collect", type=int, default=4)
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--length", type=int, default=16)
    parser.add_argument("--train-ratio", type=float, default=32.0)
    parser.add_argument("--eval-every", type=int, default=0, help="frames between evaluations (0: only at 0)")
    parser.add_argument("--eval-episodes", type=int, default=1)
    parser.add_argument("--eval-background", action="store_true", help="evaluations in their own process")
    parser.add_argument("--learner-updates", type=int, default=20, help="timed updates of the learner-only rate")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--replay-device", default="cpu", help="train.replay_device: cpu or cuda")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="also write the JSON here")
    return parser


def main(argv: Sequence[str] | None = None) -> dict:
    """Run the cases one after the other and print one line each; returns ``{"machine", "settings", "results"}``."""
    args = _parser().parse_args(argv)
    cases = parse_cases(args.cases)
    results = []
    for case in cases:
        result = measure(args, case)
        results.append(result)
        print(
            f"{result['case']:>18}: loop {result['loop_fps']:7.1f} frames/s | env {result['env_fps']:7.1f} | "
            f"learner {result['learner_fps']:7.1f} ({result['updates_per_second']:.2f} updates/s) | "
            f"{result['evaluations']} evals x {result['eval_seconds']:.1f} s | "
            f"efficiency {result['efficiency']:.3f}, overhead {result['overhead']:+.1%}, "
            f"learner busy {result['learner_busy']:.0%}",
            flush=True,
        )
    report = {"machine": machine_info(torch.device(args.device)), "settings": vars(args), "results": results}
    if args.out:
        Path(args.out).write_text(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    main()
