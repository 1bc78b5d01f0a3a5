"""Overhead of the non-finite guard: ``agent.update`` with and without it, interleaved A B A B.

Two agents with the same seed, size and batch; one is built with
``guard=NonFiniteGuard()`` (:mod:`torchrl_r2.training.guard`: a fused finite
check of the batch, the losses and the global gradient norm, read once per
update, plus a copy of the loss module's buffers). After ``--warmup`` untimed
updates each, ``--rounds`` rounds time one update of each. Reports per variant the
median, min and max wall and CPU seconds, and the ratio of medians
``guarded/unguarded``.

Usage:
    python benchmarks/bench_guard.py --size tiny --batch 16 --length 64 --rounds 20 \
        --out bench_guard.json
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from collections.abc import Sequence  # noqa: E402

import torch  # noqa: E402

from torchrl_r2 import MODEL_SIZES, R2DreamerConfig, make_agent, make_sample  # noqa: E402
from torchrl_r2.training.guard import NonFiniteGuard  # noqa: E402

__all__ = ["main"]


def _summary(values: Sequence[float]) -> dict:
    return {"median": statistics.median(values), "min": min(values), "max": max(values)}


def _guard_work(agent, sample, repeats: int) -> dict:
    """Time the guard's own work alone on the agent's tensors (after an update left gradients)."""
    guard = agent.stepper.guard
    # What the guard checks: the entries the loss module reads.
    checked = sample.select(*agent.loss_module.in_keys, strict=False)
    losses = agent.update(sample)
    buffers = [b for b in agent.loss_module.buffers() if b.is_floating_point()]
    saved = [b.detach().clone() for b in buffers]
    grads = [p.grad for p in agent.loss_module.parameters() if p.grad is not None]
    wall, cpu = time.perf_counter(), time.process_time()
    for _ in range(repeats):
        torch._foreach_copy_(saved, buffers)  # the stepper's copy of the buffers a skip restores
        grad_norm = torch.nn.utils.get_total_norm(grads)
        bool(guard.finite(checked, losses, grad_norm))
    return {"wall": (time.perf_counter() - wall) / repeats, "cpu": (time.process_time() - cpu) / repeats}


def main(argv: Sequence[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="tiny", choices=sorted(MODEL_SIZES))
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--length", type=int, default=64)
    parser.add_argument("--horizon", type=int, default=15)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--rounds", type=int, default=20)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--action-dim", type=int, default=6)
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    config = R2DreamerConfig(size=args.size, imagination_horizon=args.horizon, warmup_updates=0)
    sample = make_sample(
        config,
        args.action_dim,
        batch=args.batch,
        length=args.length,
        generator=torch.Generator().manual_seed(0),
    )
    agents = {}
    for name, guard in (("unguarded", None), ("guarded", NonFiniteGuard())):
        torch.manual_seed(0)
        agents[name] = make_agent(config, args.action_dim, guard=guard)
    for agent in agents.values():
        for _ in range(args.warmup):
            agent.update(sample)
    times = {name: {"wall_s": [], "cpu_s": []} for name in agents}
    for _ in range(args.rounds):
        for name, agent in agents.items():
            wall, cpu = time.perf_counter(), time.process_time()
            agent.update(sample)
            times[name]["wall_s"].append(time.perf_counter() - wall)
            times[name]["cpu_s"].append(time.process_time() - cpu)
    result = {
        "settings": vars(args),
        "variants": {
            name: {**t, "wall": _summary(t["wall_s"]), "cpu": _summary(t["cpu_s"])} for name, t in times.items()
        },
    }
    result["guard_work_s"] = _guard_work(agents["guarded"], sample, repeats=50)
    result["ratio_guarded_unguarded"] = {
        kind: result["variants"]["guarded"][kind]["median"] / result["variants"]["unguarded"][kind]["median"]
        for kind in ("wall", "cpu")
    }
    text = json.dumps(result, indent=2)
    if args.out:
        with open(args.out, "w") as handle:
            handle.write(text)
    print(
        json.dumps(
            {k: v for k, v in result.items() if k != "variants"}
            | {name: {kind: v[kind] for kind in ("wall", "cpu")} for name, v in result["variants"].items()},
            indent=2,
        )
    )
    return result


if __name__ == "__main__":
    main()
