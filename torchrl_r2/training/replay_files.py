"""The replay part of a checkpoint: files of rows, each written once and hard-linked into the checkpoints after it.

Every row given to the buffer has a number ``g``, its place in the write order (``0`` to
``buffer.write_count - 1``); the ring storage keeps the newest ``capacity`` rows, row ``g`` at index
``g % capacity``. A checkpoint's ``replay/`` folder holds:

- ``rows_<first>.pt``: rows ``first`` to ``first + count - 1`` (``torch.save`` of
  ``{"kind", "format", "first", "rows": {key: (count, ...) tensor}}``, plain data, about 64 MiB
  at most each), never changed once written;
- ``index.json``: the write count, the capacity and the files, in row order, whose rows cover the
  newest ``min(write count, capacity)`` rows. Written last: files it does not name are ignored.

:func:`write_replay` links (``os.link``; a copy where the file system has no hard links) the
files of the ``previous`` checkpoint, the one whose rows this buffer continues (the run's last
checkpoint written or resumed from), that still hold rows of the ring, and writes files only for
the rows added since. A checkpoint therefore writes the rows collected since the previous one,
and deleting an old checkpoint frees only the files no newer one links. The linked files'
newest row is compared with the buffer's first, so a ``previous`` of another run raises
instead of mixing two runs.

:func:`read_replay` refills an empty buffer so that each row sits at the index it had and the
writer's cursor and count are restored: the run samples on as if it had not stopped.

Latents written back into rows after they were first saved
(:func:`~torchrl_r2.training.replay.write_back`) are not saved again: after a resume those rows
start slices from the posterior they held when saved, as DreamerV3's replay (its chunks are
saved once) does. Everything else in a row never changes once written.

:func:`read_legacy_replay` reads the layout of checkpoint format 1 (TorchRL's
``ReplayBuffer.dumps``) from its raw memory-mapped files and JSON metadata, unpickling nothing.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
from pathlib import Path

import torch
from tensordict import MemoryMappedTensor, TensorDict, TensorDictBase
from torchrl.data import TensorDictReplayBuffer

from torchrl_r2.training.replay import WRITTEN_BACK, stored_rows
from torchrl_r2.training.safe_load import ArtefactError, check_format, load_plain

__all__ = ["ROWS_FILE_BYTES", "read_legacy_replay", "read_replay", "write_replay"]

#: Largest size of one rows file (fewer rows per file bound the memory a checkpoint needs).
ROWS_FILE_BYTES = 64 * 2**20
_INDEX = "index.json"
#: Entries the buffer writes itself on ``extend`` (the storage index), not saved.
_BUFFER_KEYS = ("index",)
_KIND = "torchrl_r2.replay"
_FORMATS = range(1, 2)
_WHAT = "torchrl-r2 replay rows"

log = logging.getLogger(__name__)


def _capacity(buffer: TensorDictReplayBuffer) -> int:
    return buffer.storage.max_size


def write_replay(buffer: TensorDictReplayBuffer, directory: str | Path, previous: str | Path | None = None) -> dict:
    """Write the replay part of a checkpoint into ``directory`` (created), linking what ``previous`` holds.

    Args:
        buffer (TensorDictReplayBuffer): The run's replay (rows written by ``extend`` only).
        directory (str or Path): The new checkpoint's ``replay/`` folder; must not exist.
        previous (str or Path, optional): The ``replay/`` folder of the checkpoint this buffer
            continues. Defaults to ``None`` (every row is written).

    Returns:
        The index written to ``index.json``: ``{"kind", "format", "rows", "capacity", "files":
        [[name, first, count], ...]}``.

    Raises:
        ValueError: ``previous`` holds rows that are not this buffer's.

    Examples:
        >>> import tempfile, torch
        >>> from pathlib import Path
        >>> from tensordict import TensorDict
        >>> from torchrl_r2.training.replay import make_replay_buffer
        >>> rb = make_replay_buffer(8, slice_length=2)
        >>> _ = rb.extend(TensorDict({"x": torch.arange(5)}, [5]))
        >>> folder = Path(tempfile.mkdtemp())
        >>> write_replay(rb, folder / "a")["files"]
        [['rows_000000000000.pt', 0, 5]]
        >>> _ = rb.extend(TensorDict({"x": torch.arange(5, 11)}, [6]))  # 11 rows: 0, 1 and 2 overwritten
        >>> write_replay(rb, folder / "b", previous=folder / "a")["files"]  # rows 5 to 10 are new
        [['rows_000000000000.pt', 0, 5], ['rows_000000000005.pt', 5, 6]]
    """
    directory = Path(directory)
    directory.mkdir()
    total, capacity = buffer.write_count, _capacity(buffer)
    first = max(0, total - capacity)
    files, start = _link_previous(buffer, previous, directory, first) if previous is not None else ([], first)
    files += _write_rows(buffer, directory, start, total)
    index = {"kind": _KIND, "format": _FORMATS.stop - 1, "rows": total, "capacity": capacity, "files": files}
    _record(directory, index)
    return index


def _record(directory: Path, index: dict) -> None:
    """Write ``index.json``: the rows files written before it become part of the checkpoint."""
    (directory / _INDEX).write_text(json.dumps(index))


def _read_index(directory: Path) -> dict:
    path = directory / _INDEX
    if not path.is_file():
        raise FileNotFoundError(f"{directory}: no {_INDEX} (expected the replay folder of a torchrl-r2 checkpoint).")
    try:
        index = json.loads(path.read_text())
    except ValueError as error:
        raise ArtefactError(f"{path}: not JSON ({error}); expected a replay index.") from None
    check_format(index, path, kind=_KIND, formats=_FORMATS, what="a replay index")
    return index


def _link_previous(buffer, previous, directory: Path, first: int) -> tuple[list, int]:
    """Link the previous checkpoint's files that still hold rows of the ring; return them and the first new row."""
    previous = Path(previous)
    try:
        index = _read_index(previous)
    except FileNotFoundError:
        log.info("%s has no replay index (an older layout or removed): every replay row is written", previous)
        return [], first
    if index["capacity"] != _capacity(buffer) or index["rows"] > buffer.write_count:
        raise ValueError(
            f"previous={str(previous)!r} holds {index['rows']} rows of a replay of capacity {index['capacity']}; "
            f"this buffer has {buffer.write_count} rows and capacity {_capacity(buffer)}: not its previous checkpoint."
        )
    kept = [entry for entry in index["files"] if entry[1] + entry[2] > first]
    if kept:
        name, start, count = kept[-1]
        _check_same_rows(buffer, previous / name, start, start + count - 1)
    for name, _, _ in kept:
        _link(previous / name, directory / name)
    return kept, max(first, index["rows"])


def _check_same_rows(buffer, path: Path, start: int, row: int) -> None:
    """Row ``row`` of the file at ``path`` (whose rows begin at ``start``) is the buffer's.

    The latents that training writes back may differ.
    """
    saved = _load_rows(path)[row - start]
    stored = stored_rows(buffer)[row % _capacity(buffer)]
    for key in stored.keys(include_nested=True, leaves_only=True):
        if key in WRITTEN_BACK or key in _BUFFER_KEYS:
            continue
        value = saved.get(key, None)
        if value is None or not torch.equal(value, stored.get(key).cpu()):
            raise ValueError(
                f"previous={str(path.parent)!r} holds other rows than this buffer (row {row}, entry {key!r} differs): "
                "not the checkpoint this buffer continues."
            )


def _link(source: Path, target: Path) -> None:
    try:
        os.link(source, target)
    except OSError as error:  # a file system without hard links: a copy costs time, not correctness
        log.warning("hard link %s -> %s failed (%s); copying", source, target, error)
        shutil.copyfile(source, target)


def _write_rows(buffer, directory: Path, start: int, total: int) -> list:
    """Write rows ``start`` to ``total - 1`` in files of at most :data:`ROWS_FILE_BYTES`; return their entries."""
    if start >= total:
        return []
    stored = stored_rows(buffer).exclude(*_BUFFER_KEYS)
    row_bytes = sum(v[0].numel() * v.element_size() for v in stored.values(True, True))
    per_file = max(1, ROWS_FILE_BYTES // max(row_bytes, 1))
    entries = []
    for first in range(start, total, per_file):
        count = min(per_file, total - first)
        # (count,) storage indices of the rows, wrapping around the ring
        index = torch.arange(first, first + count) % _capacity(buffer)
        rows = stored[index.to(stored.device)].cpu()
        name = f"rows_{first:012d}.pt"
        torch.save(
            {"kind": _KIND, "format": _FORMATS.stop - 1, "first": first, "rows": rows.to_dict()}, directory / name
        )
        entries.append([name, first, count])
    return entries


def _load_rows(path: Path) -> TensorDictBase:
    data = load_plain(path, what=_WHAT, mmap=True)
    check_format(data, path, kind=_KIND, formats=_FORMATS, what=_WHAT)
    rows = data.get("rows")
    sizes = {v.shape[0] for v in _leaves(rows)} if isinstance(rows, dict) else set()
    if len(sizes) != 1:
        raise ArtefactError(f"{path}: 'rows' must be tensors of one length; got lengths {sorted(sizes)}.")
    return TensorDict.from_dict(rows, batch_size=[sizes.pop()])


def _leaves(tree: dict) -> list:
    leaves = []
    for value in tree.values():
        leaves += _leaves(value) if isinstance(value, dict) else [value]
    if not all(isinstance(v, torch.Tensor) for v in leaves):
        return []
    return leaves


def read_replay(buffer: TensorDictReplayBuffer, directory: str | Path) -> None:
    """Refill an empty ``buffer`` from a checkpoint's ``replay/`` folder: same rows, indices, cursor and count.

    Args:
        buffer (TensorDictReplayBuffer): Empty, of the checkpoint's capacity.
        directory (str or Path): The ``replay/`` folder :func:`write_replay` wrote.

    Raises:
        ArtefactError: A damaged or refused file, a missing row, or another capacity (each names
            the file and what was expected).

    Examples:
        >>> import tempfile, torch
        >>> from pathlib import Path
        >>> from tensordict import TensorDict
        >>> from torchrl_r2.training.replay import make_replay_buffer, stored_rows
        >>> rb = make_replay_buffer(4, slice_length=2)
        >>> _ = rb.extend(TensorDict({"x": torch.arange(6)}, [6]))  # 4, 5, 2, 3 at indices 0 to 3
        >>> folder = Path(tempfile.mkdtemp()) / "replay"
        >>> _ = write_replay(rb, folder)
        >>> again = make_replay_buffer(4, slice_length=2)
        >>> read_replay(again, folder)
        >>> stored_rows(again)["x"].tolist(), again.write_count
        ([4, 5, 2, 3], 6)
    """
    directory = Path(directory)
    index = _read_index(directory)
    total, capacity = index["rows"], index["capacity"]
    if capacity != _capacity(buffer):
        raise ArtefactError(
            f"{directory}: the replay holds a capacity of {capacity} rows; this run's buffer has {_capacity(buffer)} "
            "(train.replay_capacity must be the checkpoint's)."
        )
    first = max(0, total - capacity)
    files = [(directory / name, start, count) for name, start, count in index["files"]]
    covered = first
    for path, start, count in files:
        if start > covered or start + count <= covered:
            raise ArtefactError(
                f"{directory / _INDEX}: its files do not cover rows {first} to {total - 1} in order "
                f"(row {covered} is missing)."
            )
        covered = start + count
    if covered != total:
        raise ArtefactError(f"{directory / _INDEX}: its files end at row {covered}; expected {total}.")
    # Storage index order: the rows past the last wrap (indices 0 ...), then the older ones.
    wrap = total - total % capacity if total > capacity else first
    for low, high in ((wrap, total), (first, wrap)):
        for path, start, count in files:
            if start + count > low and start < high:
                rows = _load_rows(path)
                if rows.shape[0] != count:
                    raise ArtefactError(f"{path}: holds {rows.shape[0]} rows; {_INDEX} says {count}.")
                buffer.extend(rows[max(low, start) - start : min(high, start + count) - start])
    if total > capacity:
        buffer.writer.load_state_dict({"_cursor": total % capacity, "_write_count": total})


def read_legacy_replay(buffer: TensorDictReplayBuffer, directory: str | Path) -> None:
    """Refill an empty ``buffer`` from the ``replay/`` folder of a format-1 checkpoint (``ReplayBuffer.dumps``).

    Only its JSON metadata and raw memory-mapped columns are read: the ``prefetch.pkl`` pickle it
    also holds (TorchRL's empty prefetch queue) is not loaded.

    Args:
        buffer (TensorDictReplayBuffer): Empty, of the checkpoint's capacity.
        directory (str or Path): The checkpoint's ``replay/`` folder.

    Raises:
        ArtefactError: Missing, damaged or unexpected metadata or columns (naming the file).
    """
    directory, storage = Path(directory), Path(directory) / "storage"
    try:
        writer = json.loads((directory / "writer" / "metadata.json").read_text())
        length = json.loads((storage / "storage_metadata.json").read_text())["len"]
        meta = json.loads((storage / "meta.json").read_text())
    except (OSError, ValueError, KeyError) as error:
        raise ArtefactError(f"{directory}: not the replay folder of a format-1 checkpoint ({error}).") from None
    columns = {}
    for key, entry in meta.items():
        if key in ("shape", "device", "_type", *_BUFFER_KEYS):
            continue
        if not isinstance(entry, dict) or "dtype" not in entry or "_type" in entry:
            raise ArtefactError(f"{storage / 'meta.json'}: entry {key!r} is not a plain tensor column.")
        dtype = getattr(torch, str(entry["dtype"]).removeprefix("torch."), None)
        shape = torch.Size(entry["shape"])
        path = storage / f"{key}.memmap"
        if not isinstance(dtype, torch.dtype) or shape[0] != _capacity(buffer):
            raise ArtefactError(
                f"{path}: {entry['dtype']} {list(shape)}; expected a tensor column of "
                f"{_capacity(buffer)} rows (train.replay_capacity must be the checkpoint's)."
            )
        if not path.is_file() or path.stat().st_size != shape.numel() * dtype.itemsize:
            raise ArtefactError(f"{path}: missing or truncated (expected {shape.numel() * dtype.itemsize} bytes).")
        columns[key] = MemoryMappedTensor.from_filename(path, dtype=dtype, shape=shape)
    rows = TensorDict(columns, [_capacity(buffer)])
    for start in range(0, length, 16_384):  # bounded copies
        buffer.extend(rows[start : min(length, start + 16_384)])
    buffer.writer.load_state_dict({"_cursor": writer["cursor"], "_write_count": writer.get("write_count", length)})
