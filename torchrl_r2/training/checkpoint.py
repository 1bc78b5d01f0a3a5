"""Atomic checkpoints of a run: learner, schedule, counters, RNG and the replay buffer.

Layout under ``<run_dir>/checkpoints/``: one directory per checkpoint,
``step_<frames>/`` holding ``state.pt`` and ``replay/`` (``ReplayBuffer.dumps``),
plus a ``latest`` file naming the newest complete one. A checkpoint is written
into a hidden temporary directory and renamed into place, and ``latest`` is
replaced atomically afterwards, so a kill at any moment leaves the previous
checkpoint intact and loadable.
"""
from __future__ import annotations

import os
import random
import shutil
from pathlib import Path

import numpy as np
import torch
from torchrl.data import TensorDictReplayBuffer

__all__ = ["save_checkpoint", "load_checkpoint", "resolve_checkpoint", "rng_state", "set_rng_state"]

_STATE = "state.pt"
_REPLAY = "replay"
_LATEST = "latest"


def rng_state() -> dict:
    """Python, numpy and torch (CPU and CUDA) random states."""
    state = {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict) -> None:
    """Restore :func:`rng_state` output."""
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def _write_text_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w") as handle:
        handle.write(text)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)


def save_checkpoint(
    run_dir: str | Path,
    frames: int,
    state: dict,
    buffer: TensorDictReplayBuffer,
    *,
    keep: int = 2,
) -> Path:
    """Write a checkpoint atomically and return its directory.

    Args:
        run_dir (str or Path): The run directory.
        frames (int): Frame counter, names the checkpoint.
        state (dict): Everything but the replay buffer (``torch.save``-able).
        buffer (TensorDictReplayBuffer): Saved with ``buffer.dumps``.
        keep (int, optional): Newest checkpoints to keep. Defaults to ``2``.
    """
    root = Path(run_dir) / "checkpoints"
    root.mkdir(parents=True, exist_ok=True)
    name = f"step_{frames:010d}"
    final, tmp = root / name, root / f".tmp_{name}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    torch.save(state, tmp / _STATE)
    buffer.dumps(tmp / _REPLAY)
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    _write_text_atomic(root / _LATEST, name)
    complete = sorted(p for p in root.glob("step_*") if p.is_dir())
    for old in complete[:-keep]:
        shutil.rmtree(old, ignore_errors=True)
    for stale in root.glob(".tmp_*"):
        shutil.rmtree(stale, ignore_errors=True)
    return final


def resolve_checkpoint(path: str | Path) -> Path:
    """Return the checkpoint directory for a run directory or a checkpoint directory.

    Raises:
        FileNotFoundError: naming the path when no complete checkpoint is found.
    """
    path = Path(path)
    if (path / _STATE).is_file():
        return path
    root = path / "checkpoints"
    latest = root / _LATEST
    if latest.is_file():
        candidate = root / latest.read_text().strip()
        if (candidate / _STATE).is_file():
            return candidate
    raise FileNotFoundError(
        f"resume={str(path)!r}: no checkpoint there (expected a run directory with "
        f"checkpoints/{_LATEST}, or a checkpoint directory with {_STATE})."
    )


def load_checkpoint(path: str | Path, buffer: TensorDictReplayBuffer) -> dict:
    """Load a checkpoint into ``buffer`` and return its state dict."""
    directory = resolve_checkpoint(path)
    state = torch.load(directory / _STATE, weights_only=False)
    buffer.loads(directory / _REPLAY)
    return state
