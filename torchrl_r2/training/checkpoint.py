"""Atomic checkpoints of a run: learner, schedule, counters, RNG and the replay buffer, as plain data.

Layout under ``<run_dir>/checkpoints/``: one directory per checkpoint,
``step_<frames>/`` holding ``state.pt`` and ``replay/``
(:mod:`~torchrl_r2.training.replay_files`: files of rows, each written once and hard-linked
into the checkpoints after it, and the ``index.json`` naming them), plus a ``latest`` file naming
the newest complete one. A checkpoint is written into a hidden temporary directory, flushed to
disk (``fsync`` of every file and directory), and renamed into place. ``latest`` is then replaced
atomically. Only after that are old checkpoints pruned. So a kill (or a power loss) at any moment
leaves the checkpoint that ``latest`` names intact and loadable, and since each checkpoint
links the previous one's rows files before it is published, pruning the previous one frees only
rows no newer checkpoint holds. The test ``tests/training/test_kill.py`` kills training runs
during updates and inside each step of this function to check it.

Two rules keep ``latest`` valid:

- A directory that already exists is never replaced. Writing again at the same
  frame count (the end-of-run checkpoint, or a run resumed from an older
  checkpoint) uses the next free name, ``step_<frames>.<n>``.
- Pruning keeps the newest ``keep`` checkpoints up to the one just written. It also
  deletes checkpoints with *more* frames. Those were left by a run that was killed
  after it wrote them but before it updated ``latest``. A resumed run continues
  from an earlier state and makes them stale.

Nothing loaded can run code (:mod:`~torchrl_r2.training.safe_load`). ``state.pt`` is
``{"kind": "torchrl_r2.checkpoint", "format": 2, "state": ...}`` with tensors and plain data
only (:func:`save_checkpoint` refuses anything else), read with ``torch.load(weights_only=True)``.
Checkpoints of format 1 (torchrl-r2 before this layout: numpy's random state as an array, the
replay as TorchRL's ``ReplayBuffer.dumps``) load too, read as safely: numpy's array
reconstruction is the one allowlist (:data:`~torchrl_r2.training.safe_load.LEGACY_NUMPY_GLOBALS`),
the replay comes from its raw memory-mapped files, and the resumed run's next checkpoint is
format 2.
"""

from __future__ import annotations

import logging
import os
import random
import re
import shutil
from collections import OrderedDict
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import torch
from torchrl.data import TensorDictReplayBuffer

from torchrl_r2.training.replay_files import read_legacy_replay, read_replay, write_replay
from torchrl_r2.training.safe_load import LEGACY_NUMPY_GLOBALS, ArtefactError, check_format, load_plain

__all__ = [
    "CHECKPOINT_FORMAT",
    "checkpoint_order",
    "check_plain",
    "load_checkpoint",
    "load_checkpoint_state",
    "resolve_checkpoint",
    "rng_state",
    "save_checkpoint",
    "set_rng_state",
    "write_text_atomic",
]

#: The format of ``state.pt`` this version writes (1: before plain data and incremental replay).
CHECKPOINT_FORMAT = 2
_KIND = "torchrl_r2.checkpoint"
_WHAT = "a torchrl-r2 checkpoint's state.pt"
_STATE = "state.pt"
_REPLAY = "replay"
_LATEST = "latest"
# step_<frames> or step_<frames>.<revision>
_ABANDONED = "abandoned"
_NAME = re.compile(r"step_(\d+)(?:\.(\d+))?")

log = logging.getLogger(__name__)


def rng_state() -> dict:
    """Python, numpy and torch (CPU and CUDA) random states, as plain data (tensors, tuples, numbers).

    Examples:
        >>> import random
        >>> state = rng_state()
        >>> first = random.random()
        >>> set_rng_state(state)
        >>> random.random() == first, sorted(state["numpy"])
        (True, ['bit_generator', 'gauss', 'has_gauss', 'state'])
    """
    state = {
        "python": random.getstate(),
        "numpy": _plain_numpy_state(np.random.get_state(legacy=False)),
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _plain_numpy_state(state) -> dict:
    """numpy's global random state (``get_state``, either form) with its key as an int64 tensor."""
    if isinstance(state, tuple):  # the legacy form, as format 1 checkpoints hold it
        name, key, position, has_gauss, gauss = state
        state = {"bit_generator": name, "state": {"key": key, "pos": position}, "has_gauss": has_gauss, "gauss": gauss}
    inner = state["state"]
    return {
        **state,
        "state": {"key": torch.as_tensor(np.asarray(inner["key"], dtype=np.int64)), "pos": int(inner["pos"])},
    }


def set_rng_state(state: dict) -> None:
    """Restore :func:`rng_state` output."""
    random.setstate(state["python"])
    numpy_state = state["numpy"]
    key = numpy_state["state"]["key"].numpy().astype(np.uint32)
    np.random.set_state({**numpy_state, "state": {**numpy_state["state"], "key": key}})
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def check_plain(value, where: str = "state") -> None:
    """Raise ``TypeError`` naming the first entry of ``value`` that is not a tensor or plain data.

    Plain data is what ``torch.load(weights_only=True)`` rebuilds without running code: dicts
    (ordered too), lists, tuples, strings, numbers, booleans and ``None``.

    Examples:
        >>> import torch
        >>> check_plain({"weights": torch.ones(2), "counters": {"frames": 10}, "name": "run"})
        >>> import numpy as np
        >>> check_plain({"history": [{"return": np.float64(1.5)}]})  # doctest: +NORMALIZE_WHITESPACE
        Traceback (most recent call last):
        ...
        TypeError: state['history'][0]['return'] is a float64, not a tensor or plain data (dict, list, tuple, str, int,
            float, bool, None): a checkpoint holds only what loads without running code.
    """
    # Exact types: numpy's float64 is a float, but pickles as a numpy global weights_only refuses.
    if value is None or isinstance(value, torch.Tensor) or type(value) in (str, int, float, bool):
        return
    if isinstance(value, Mapping) and type(value) in (dict, OrderedDict):
        for key, item in value.items():
            if not isinstance(key, (str, int)):
                raise TypeError(f"{where} has a key of type {type(key).__name__}; keys must be str or int.")
            check_plain(item, f"{where}[{key!r}]")
        return
    if type(value) in (list, tuple):
        for number, item in enumerate(value):
            check_plain(item, f"{where}[{number}]")
        return
    raise TypeError(
        f"{where} is a {type(value).__name__}, not a tensor or plain data (dict, list, tuple, str, int, float, "
        "bool, None): a checkpoint holds only what loads without running code."
    )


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
    previous: str | Path | None = None,
) -> Path:
    """Write a checkpoint atomically and return its directory.

    Args:
        run_dir (str or Path): The run directory.
        frames (int): Frame counter, names the checkpoint.
        state (dict): Everything but the replay buffer: tensors and plain data only
            (:func:`check_plain`).
        buffer (TensorDictReplayBuffer): Its rows go to ``replay/``
            (:func:`~torchrl_r2.training.replay_files.write_replay`).
        keep (int, optional): Newest checkpoints to keep (>= 1). Defaults to ``2``.
        previous (str or Path, optional): The checkpoint directory whose replay this buffer
            continues (the run's last one written or resumed from): its rows files are linked,
            and only the rows added since are written. Defaults to ``None`` (all rows written).

    Returns:
        The checkpoint directory, ``<run_dir>/checkpoints/step_<frames>[.<n>]``.

    Raises:
        TypeError: ``state`` holds something other than tensors and plain data.

    Examples:
        >>> import tempfile, torch
        >>> from tensordict import TensorDict
        >>> from torchrl_r2.training.replay import make_replay_buffer
        >>> rb = make_replay_buffer(40, slice_length=4)
        >>> _ = rb.extend(TensorDict({"x": torch.arange(6.0)}, [6]))
        >>> with tempfile.TemporaryDirectory() as run:
        ...     first = save_checkpoint(run, 10, {"frames": 10}, rb)
        ...     again = save_checkpoint(run, 10, {"frames": 10}, rb, previous=first)
        ...     print(first.name, again.name, resolve_checkpoint(run).name)
        step_0000000010 step_0000000010.1 step_0000000010.1
    """
    if keep < 1:
        raise ValueError(f"keep must be >= 1, got {keep}.")
    check_plain(state)
    root = Path(run_dir) / "checkpoints"
    root.mkdir(parents=True, exist_ok=True)
    name = _free_name(root, frames)
    final, tmp = root / name, root / f".tmp_{name}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    torch.save({"kind": _KIND, "format": CHECKPOINT_FORMAT, "state": state}, tmp / _STATE)
    write_replay(buffer, tmp / _REPLAY, None if previous is None else Path(previous) / _REPLAY)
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


def load_checkpoint_state(path: str | Path, *, map_location=None) -> dict:
    """The state dict a checkpoint holds (what :func:`save_checkpoint` was given), without its replay.

    Read with ``torch.load(weights_only=True)``: a file that would run code is refused.
    A format-1 checkpoint comes back converted (numpy's random state as plain data).

    Args:
        path (str or Path): A run directory or a checkpoint directory (:func:`resolve_checkpoint`).
        map_location (optional): ``torch.load``'s. Defaults to ``None``.

    Raises:
        FileNotFoundError: No complete checkpoint at ``path``.
        ArtefactError: ``state.pt`` is refused, damaged, of another kind or of a newer format
            (the message names the file and what was expected).

    Examples:
        >>> import tempfile
        >>> from tensordict import TensorDict
        >>> from torchrl_r2.training.replay import make_replay_buffer
        >>> rb = make_replay_buffer(10, slice_length=2)
        >>> _ = rb.extend(TensorDict({"x": torch.arange(3)}, [3]))
        >>> with tempfile.TemporaryDirectory() as run:
        ...     _ = save_checkpoint(run, 3, {"frames": 3}, rb)
        ...     load_checkpoint_state(run)
        {'frames': 3}
    """
    return _read_state(resolve_checkpoint(path), map_location)[0]


def _read_state(directory: Path, map_location=None) -> tuple[dict, int]:
    path = directory / _STATE
    try:
        data = load_plain(path, what=_WHAT, map_location=map_location)
    except ArtefactError as refused:
        legacy = _legacy_state(path, map_location)
        if legacy is None:
            raise refused from None
        return legacy, 1
    check_format(data, path, kind=_KIND, formats=range(CHECKPOINT_FORMAT, CHECKPOINT_FORMAT + 1), what=_WHAT)
    return data["state"], CHECKPOINT_FORMAT


def _legacy_state(path: Path, map_location) -> dict | None:
    """A format-1 ``state.pt`` (it needs numpy's array globals), converted; ``None`` when it is not one."""
    try:  # torch's scan of the pickle's globals: reads opcodes, runs nothing
        unsafe = set(torch.serialization.get_unsafe_globals_in_checkpoint(path))
    except Exception:
        return None
    if not unsafe or not unsafe <= {f"{g.__module__}.{g.__qualname__}" for g in LEGACY_NUMPY_GLOBALS}:
        return None
    state = load_plain(path, what=_WHAT, map_location=map_location, allow=LEGACY_NUMPY_GLOBALS)
    if not isinstance(state, dict) or "kind" in state or not {"agent", "counters", "rng"} <= set(state):
        return None
    return {**state, "rng": {**state["rng"], "numpy": _plain_numpy_state(state["rng"]["numpy"])}}


def load_checkpoint(path: str | Path, buffer: TensorDictReplayBuffer) -> dict:
    """Load a checkpoint's replay into the empty ``buffer`` and return its state dict.

    Args:
        path (str or Path): A run directory or a checkpoint directory.
        buffer (TensorDictReplayBuffer): Empty, of the run's capacity.

    Returns:
        The state :func:`save_checkpoint` was given (see :func:`load_checkpoint_state`).

    Raises:
        FileNotFoundError: No complete checkpoint at ``path``.
        ArtefactError: A file of the checkpoint is refused, damaged or does not fit (named).
    """
    directory = resolve_checkpoint(path)
    state, version = _read_state(directory)
    (read_replay if version == CHECKPOINT_FORMAT else read_legacy_replay)(buffer, directory / _REPLAY)
    return state
