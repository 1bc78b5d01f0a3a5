"""Atomic checkpoints of a run: learner, schedule, counters, RNG and the replay buffer.

Layout under ``<run_dir>/checkpoints/``: one directory per checkpoint,
``step_<frames>/`` holding ``state.pt`` and ``replay/`` (``ReplayBuffer.dumps``),
plus a ``latest`` file naming the newest complete one. A checkpoint is written
into a hidden temporary directory, flushed to disk (``fsync`` of every file and
directory), and renamed into place. ``latest`` is then replaced atomically. Only
after that are old checkpoints pruned. So a kill (or a power loss) at any moment
leaves the checkpoint that ``latest`` names intact and loadable. The test
``tests/training/test_kill.py`` kills training runs during updates and inside each
step of this function to check it.

Two rules keep ``latest`` valid:

- A directory that already exists is never replaced. Writing again at the same
  frame count (the end-of-run checkpoint, or a run resumed from an older
  checkpoint) uses the next free name, ``step_<frames>.<n>``.
- Pruning keeps the newest ``keep`` checkpoints up to the one just written. It also
  deletes checkpoints with *more* frames. Those were left by a run that was killed
  after it wrote them but before it updated ``latest``. A resumed run continues
  from an earlier state and makes them stale.
"""
from __future__ import annotations

import logging
import os
import random
import re
import shutil
from pathlib import Path

import numpy as np
import torch
from torchrl.data import TensorDictReplayBuffer

__all__ = [
    "checkpoint_order",
    "save_checkpoint",
    "load_checkpoint",
    "resolve_checkpoint",
    "rng_state",
    "set_rng_state",
    "write_text_atomic",
]

_STATE = "state.pt"
_REPLAY = "replay"
_LATEST = "latest"
# step_<frames> or step_<frames>.<revision>
_ABANDONED = "abandoned"
_NAME = re.compile(r"step_(\d+)(?:\.(\d+))?")

log = logging.getLogger(__name__)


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


def _fsync_dir(path: Path) -> None:
    descriptor = os.open(path, os.O_RDONLY)
    try:
        os.fsync(descriptor)
    finally:
        os.close(descriptor)


def _fsync_tree(root: Path) -> None:
    """Flush every file, then every directory (deepest first), under ``root`` to disk."""
    for directory, _, files in os.walk(root, topdown=False):
        for name in files:
            with open(os.path.join(directory, name), "rb") as handle:
                os.fsync(handle.fileno())
        _fsync_dir(Path(directory))


def write_text_atomic(path: str | Path, text: str) -> None:
    """Replace ``path`` by ``text`` atomically and durably (temporary file, ``fsync``, rename).

    A reader sees the old text or the new one, never a mix, also after a crash.

    Args:
        path (str or Path): The file to (re)write.
        text (str): Its new content.

    Examples:
        >>> import tempfile
        >>> from pathlib import Path
        >>> with tempfile.TemporaryDirectory() as folder:
        ...     write_text_atomic(Path(folder) / "latest", "step_0000000010")
        ...     write_text_atomic(Path(folder) / "latest", "step_0000000020")
        ...     (Path(folder) / "latest").read_text(), sorted(p.name for p in Path(folder).iterdir())
        ('step_0000000020', ['latest'])
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w") as handle:
        handle.write(text)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)


def checkpoint_order(path: str | Path) -> tuple[int, int] | None:
    """``(frames, revision)`` of a checkpoint directory ``step_<frames>[.<revision>]``, ``None`` for anything else.

    Checkpoints sort by it, oldest first; ``frames`` is the run's frame count when it was written.

    Args:
        path (str or Path): A directory (a path that is not one gives ``None``).

    Examples:
        >>> import tempfile
        >>> from pathlib import Path
        >>> with tempfile.TemporaryDirectory() as folder:
        ...     (Path(folder) / "step_0000000040.1").mkdir()
        ...     checkpoint_order(Path(folder) / "step_0000000040.1"), checkpoint_order(folder)
        ((40, 1), None)
    """
    path = Path(path)
    match = _NAME.fullmatch(path.name)
    return (int(match.group(1)), int(match.group(2) or 0)) if match and path.is_dir() else None


def _free_path(directory: Path, name: str) -> Path:
    """``directory / name``, with ``-<n>`` appended when that exists already."""
    path, count = directory / name, 0
    while path.exists():
        count += 1
        path = directory / f"{name}-{count}"
    return path


def _checkpoints(root: Path) -> list[Path]:
    """Complete checkpoint directories (renamed into place), oldest first."""
    return sorted((p for p in root.glob("step_*") if checkpoint_order(p) is not None), key=checkpoint_order)


def _free_name(root: Path, frames: int) -> str:
    name, revision = f"step_{frames:010d}", 0
    while (root / (name if not revision else f"{name}.{revision}")).exists():
        revision += 1
    return name if not revision else f"{name}.{revision}"


def _prune(root: Path, newest: Path, keep: int) -> None:
    frames = checkpoint_order(newest)[0]
    # Newer than the one just written: left by a process killed before publishing them, or a
    # run resumed from an older checkpoint. They are not this timeline's, but may be someone's
    # data: moved aside into ``abandoned/`` (which resume never reads), not deleted.
    stale = [p for p in _checkpoints(root) if p != newest and checkpoint_order(p)[0] > frames]
    if stale:
        (root / _ABANDONED).mkdir(exist_ok=True)
    for path in stale:
        log.warning("moving %s (newer than the checkpoint just written) into %s/", path.name, _ABANDONED)
        os.replace(path, _free_path(root / _ABANDONED, path.name))
    older = [p for p in _checkpoints(root) if p != newest and checkpoint_order(p)[0] <= frames]
    for old in older[: max(len(older) - (keep - 1), 0)]:
        shutil.rmtree(old, ignore_errors=True)
    for tmp in root.glob(".tmp_*"):
        shutil.rmtree(tmp, ignore_errors=True)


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
        keep (int, optional): Newest checkpoints to keep (>= 1). Defaults to ``2``.

    Returns:
        The checkpoint directory, ``<run_dir>/checkpoints/step_<frames>[.<n>]``.

    Examples:
        >>> import tempfile, torch
        >>> from tensordict import TensorDict
        >>> from torchrl_r2.training.replay import make_replay_buffer
        >>> rb = make_replay_buffer(40, slice_length=4)
        >>> _ = rb.extend(TensorDict({"x": torch.arange(6.0)}, [6]))
        >>> with tempfile.TemporaryDirectory() as run:
        ...     first = save_checkpoint(run, 10, {"frames": 10}, rb)
        ...     again = save_checkpoint(run, 10, {"frames": 10}, rb)
        ...     print(first.name, again.name, resolve_checkpoint(run).name)
        step_0000000010 step_0000000010.1 step_0000000010.1
    """
    if keep < 1:
        raise ValueError(f"keep must be >= 1, got {keep}.")
    root = Path(run_dir) / "checkpoints"
    root.mkdir(parents=True, exist_ok=True)
    name = _free_name(root, frames)
    final, tmp = root / name, root / f".tmp_{name}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    torch.save(state, tmp / _STATE)
    buffer.dumps(tmp / _REPLAY)
    _fsync_tree(tmp)
    os.replace(tmp, final)
    _fsync_dir(root)
    write_text_atomic(root / _LATEST, name)
    _prune(root, final, keep)
    return final


def resolve_checkpoint(path: str | Path) -> Path:
    """Return the checkpoint directory for a run directory or a checkpoint directory.

    For a run directory this is the checkpoint ``latest`` names; should that file be
    missing or name a deleted directory (a damaged disk, a manual clean-up), the
    newest complete checkpoint, with a warning.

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
    complete = [p for p in _checkpoints(root) if (p / _STATE).is_file()] if root.is_dir() else []
    if complete:
        log.warning("%s does not name a complete checkpoint; using the newest one, %s", latest, complete[-1])
        return complete[-1]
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
