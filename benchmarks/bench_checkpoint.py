"""Cost of a run's checkpoint: bytes written, seconds and peak extra memory, with the replay a preset holds.

The replay buffer is filled with frame rows of a preset's schema (pixels ``(3, 64, 64)`` uint8, the
model size's latents, the task's action size; :mod:`torchrl_r2.training.frames`) up to ``--fill``
rows, checkpointed once, then given ``--new`` more rows (what one ``checkpoint.every`` interval
collects) and checkpointed again: the second checkpoint is the steady-state cost. The learner's
state is left out (``{"frames": n}``): its size does not depend on the replay. For each
checkpoint: ``bytes_written`` (``write_bytes`` of ``/proc/self/io``: what this process sent to
the disk, memory-mapped writes included), ``new_bytes_on_disk`` (the files it added, hard links
to earlier ones not counted), ``seconds`` and the peak extra memory during the write:
``peak_rss_extra`` (``VmHWM`` after a reset, minus the RSS before) and ``peak_anon_extra``
(anonymous memory, sampled every 5 ms; memory-mapped file pages the kernel can drop are not in it).

Presets (the recipe's): ``paper`` (12M model: latents 512 + 2048 floats, walker action 6, capacity
500,000 rows, a checkpoint every 50,000 frames = 25,050 rows at action repeat 2) and ``cpu_demo``
(tiny: 128 + 256, cartpole action 1, capacity 100,000, a checkpoint every 5,000 frames = 1,255
rows at action repeat 4; the run ends at about 10,040 rows).

Usage:
    python benchmarks/bench_checkpoint.py --preset cpu_demo --fill 10040 --new 1255 --out ckpt.json
    python benchmarks/bench_checkpoint.py --preset paper --fill 500000 --new 25050 --memmap --dir /tmp/x
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import inspect  # noqa: E402
import json  # noqa: E402
import shutil  # noqa: E402
import tempfile  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from pathlib import Path  # noqa: E402

import torch  # noqa: E402
from tensordict import TensorDict  # noqa: E402

from torchrl_r2.training.checkpoint import save_checkpoint  # noqa: E402
from torchrl_r2.training.replay import make_replay_buffer  # noqa: E402

__all__ = ["PRESETS", "main"]

#: Row schema and sizes of each preset: latent sizes, action size, replay capacity, rows per checkpoint interval.
PRESETS = {
    "paper": {"state": 512, "belief": 2048, "action": 6, "capacity": 500_000, "interval": 25_050},
    "cpu_demo": {"state": 128, "belief": 256, "action": 1, "capacity": 100_000, "interval": 1_255},
}


def _rows(preset: dict, first: int, count: int) -> TensorDict:
    """``count`` frame rows numbered from ``first`` (one env; pixels a cheap non-zero pattern)."""
    index = torch.arange(first, first + count)
    pixels = (index % 251 + 1).to(torch.uint8).reshape(-1, 1, 1, 1).expand(count, 3, 64, 64).contiguous()
    flag = torch.zeros(count, 1, dtype=torch.bool)
    return TensorDict(
        {
            "pixels": pixels,
            "reward": torch.ones(count, 1),
            "is_first": flag,
            "done": flag.clone(),
            "terminated": flag.clone(),
            "truncated": flag.clone(),
            "action": torch.zeros(count, preset["action"]),
            "state": torch.zeros(count, preset["state"]),
            "belief": torch.zeros(count, preset["belief"]),
            "stream": torch.zeros(count, dtype=torch.long),
            "step": index,
            "episode": index // 500,
        },
        [count],
    )


def _fill(buffer, preset: dict, first: int, count: int, piece: int = 20_000) -> None:
    for start in range(first, first + count, piece):
        buffer.extend(_rows(preset, start, min(piece, first + count - start)))


def _status(field: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) * 1024
    raise KeyError(field)


def _written() -> int:
    for line in Path("/proc/self/io").read_text().splitlines():
        if line.startswith("write_bytes:"):
            return int(line.split()[1])
    raise KeyError("write_bytes")


def _disk_bytes(root: Path) -> int:
    """Bytes of the distinct files under ``root`` (a file hard-linked twice counts once)."""
    seen, total = set(), 0
    for path in root.rglob("*"):
        if path.is_file():
            stat = path.stat()
            if stat.st_ino not in seen:
                seen.add(stat.st_ino)
                total += stat.st_size
    return total


def _measured(write) -> tuple[Path, dict]:
    Path("/proc/self/clear_refs").write_text("5")  # resets VmHWM to the current RSS
    rss, anon = _status("VmRSS"), _status("RssAnon")
    peak = {"anon": anon}
    stop = threading.Event()

    def sample():
        while not stop.wait(0.005):
            peak["anon"] = max(peak["anon"], _status("RssAnon"))

    sampler = threading.Thread(target=sample, daemon=True)
    written, start = _written(), time.perf_counter()
    sampler.start()
    try:
        path = write()
    finally:
        seconds = time.perf_counter() - start
        stop.set()
        sampler.join()
    return path, {
        "seconds": seconds,
        "bytes_written": _written() - written,
        "peak_rss_extra": _status("VmHWM") - rss,
        "peak_anon_extra": peak["anon"] - anon,
    }


def main(argv: Sequence[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="cpu_demo", choices=sorted(PRESETS))
    parser.add_argument("--fill", type=int, help="rows before the first checkpoint (default: the capacity)")
    parser.add_argument("--new", type=int, help="rows between the checkpoints (default: the preset's interval)")
    parser.add_argument("--memmap", action="store_true", help="a memory-mapped replay (train.replay_memmap)")
    parser.add_argument("--dir", help="where the run directory goes (default: a temporary folder)")
    parser.add_argument("--out", help="also write the JSON here")
    args = parser.parse_args(argv)
    preset = PRESETS[args.preset]
    fill = preset["capacity"] if args.fill is None else args.fill
    new = preset["interval"] if args.new is None else args.new
    work = Path(tempfile.mkdtemp(dir=args.dir))
    try:
        buffer = make_replay_buffer(preset["capacity"], 2, memmap_dir=work / "replay_memmap" if args.memmap else None)
        _fill(buffer, preset, 0, fill)
        incremental = "previous" in inspect.signature(save_checkpoint).parameters
        run = work / "run"
        results, previous = {}, None
        for name, rows in (("first", fill), ("second", fill + new)):
            if name == "second":
                _fill(buffer, preset, fill, new)
            before = _disk_bytes(run) if run.exists() else 0
            extra = {"previous": previous} if incremental else {}
            previous, results[name] = _measured(
                lambda r=rows, e=extra: save_checkpoint(run, r, {"frames": r}, buffer, keep=2, **e)
            )
            results[name]["new_bytes_on_disk"] = _disk_bytes(run) - before
            results[name]["rows"] = rows
        report = {
            "preset": args.preset,
            "capacity": preset["capacity"],
            "fill": fill,
            "new": new,
            "memmap": args.memmap,
            "incremental": incremental,
            "row_bytes": sum(v.element_size() * v[0].numel() for v in _rows(preset, 0, 1).values()),
            "torch_threads": torch.get_num_threads(),
            "cpu_capability": torch.backends.cpu.get_cpu_capability(),
            **results,
        }
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print(json.dumps(report, indent=2))
    if args.out:
        Path(args.out).write_text(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    main()
