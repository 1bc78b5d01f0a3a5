"""Tiny end-to-end R2-Dreamer learner demo on CPU (synthetic replay batches).

Builds the full learner (world model, Barlow Twins loss, DreamerV3 actor and
critic losses, LaProp + AGC) with :func:`torchrl_r2.make_agent`, then runs
``--updates`` learner updates on one fixed synthetic ``[B, T]`` batch and prints
every loss term, the parameter counts and the seconds per update. The world-model
loss falls as the model fits the batch.

Usage::

    python examples/learner_demo.py --method r2dreamer --updates 30
"""

from __future__ import annotations

import argparse
import json
import time

import torch
from tqdm import tqdm

from torchrl_r2 import R2DreamerConfig, make_agent, make_sample, method_names


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--method", default="r2dreamer", choices=method_names())
    parser.add_argument("--size", default="tiny")
    parser.add_argument("--updates", type=int, default=30)
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--length", type=int, default=32)
    parser.add_argument("--lr", type=float, default=1e-3, help="higher than the paper's 4e-5 to fit quickly")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.updates < 2:
        parser.error(f"--updates must be >= 2, got {args.updates}")

    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    config = R2DreamerConfig(size=args.size, method=args.method, lr=args.lr, warmup_updates=0)
    agent = make_agent(config, action_dim=6)
    print(json.dumps({"parameters": agent.nets.parameter_counts()}))
    batch = make_sample(
        config,
        action_dim=6,
        batch=args.batch,
        length=args.length,
        generator=torch.Generator().manual_seed(args.seed),
    )

    def world_model_loss(metrics) -> float:
        return sum(v.item() for k, v in metrics.items() if k.startswith("loss_model_"))

    times, first = [], None
    progress = tqdm(range(args.updates), desc=f"{args.method} updates", unit="update")
    for _ in progress:
        start = time.perf_counter()
        metrics = agent.update(batch)
        times.append(time.perf_counter() - start)
        first = world_model_loss(metrics) if first is None else first
        progress.set_postfix(world_model_loss=f"{world_model_loss(metrics):.3f}")
    last = {k: round(v.item(), 4) for k, v in metrics.items() if k.startswith("loss_")}
    summary = {
        "method": args.method,
        "size": args.size,
        "batch": [args.batch, args.length],
        "seconds_per_update_median": sorted(times[1:])[len(times[1:]) // 2],
        "world_model_loss_first": round(first, 4),
        "world_model_loss_last": round(world_model_loss(metrics), 4),
        "last_losses": last,
    }
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
