"""Load the files torchrl-r2 writes without running code, and say clearly why one does not load.

Checkpoints (``state.pt``), replay chunks and policy files are ``torch.save`` archives of
tensors and plain data: dicts, lists, tuples, strings, numbers, booleans and ``None``. They are
read with ``torch.load(weights_only=True)``, whose unpickler builds only those, so a file that
would call anything else (``os.system``, a class of some package) is refused before any of it
runs. Each of our files carries ``{"kind": ..., "format": n}``: a file of another kind, or of a
newer format than this version reads, is named and refused too.

One allowlist exists, and only for reading checkpoints written before format 2
(:data:`LEGACY_NUMPY_GLOBALS`): numpy's array reconstruction, which those checkpoints used for
numpy's random state. These build arrays of plain numbers and call nothing else.

Every failure raises one :class:`ArtefactError` naming the file, what was expected and what
was found.
"""

from __future__ import annotations

import pickle
import re
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

__all__ = ["ArtefactError", "LEGACY_NUMPY_GLOBALS", "check_format", "check_tensors", "load_plain"]

#: What checkpoints of format 1 (numpy's random state as an array) need beyond plain data.
LEGACY_NUMPY_GLOBALS = (np._core.multiarray._reconstruct, np.ndarray, np.dtype, type(np.dtype(np.uint32)))


class ArtefactError(ValueError):
    """A file of ours that cannot be used: refused (it would run code), damaged, of another kind or format, or
    holding a tensor that does not fit the model. The message names the file, what was expected and what came."""


def load_plain(path: str | Path, *, what: str, map_location=None, mmap: bool = False, allow: tuple = ()) -> Any:
    """``torch.load(path, weights_only=True)``, with one :class:`ArtefactError` for each way it can fail.

    Args:
        path (str or Path): The file.
        what (str): What the file should be, for the messages (``"a torchrl-r2 checkpoint"``).
        map_location (optional): ``torch.load``'s. Defaults to ``None``.
        mmap (bool, optional): Map the tensors' storage from the file instead of reading it.
            Defaults to ``False``.
        allow (tuple, optional): Globals allowed beyond plain data (only
            :data:`LEGACY_NUMPY_GLOBALS` is ever passed). Defaults to ``()``.

    Returns:
        The loaded object: tensors in plain containers.

    Raises:
        FileNotFoundError: No file at ``path``.
        ArtefactError: Refused (a global that is not plain data; nothing of the file ran),
            truncated or damaged, or not a ``torch.save`` file.

    Examples:
        >>> import os, tempfile, torch
        >>> folder = tempfile.mkdtemp()
        >>> torch.save({"format": 1, "x": torch.ones(2)}, f"{folder}/good.pt")
        >>> load_plain(f"{folder}/good.pt", what="a test file")["x"]
        tensor([1., 1.])
        >>> class Hostile:
        ...     def __reduce__(self):
        ...         return (os.system, (f"touch {folder}/marker",))
        >>> torch.save({"x": Hostile()}, f"{folder}/hostile.pt")
        >>> load_plain(f"{folder}/hostile.pt", what="a test file")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        torchrl_r2.training.safe_load.ArtefactError: .../hostile.pt: refused: loading it would call posix.system, ...
        >>> os.path.exists(f"{folder}/marker")
        False
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file (expected {what}).")
    try:
        with warnings.catch_warnings(), torch.serialization.safe_globals(list(allow)):
            # A pickle of a protocol torch.load does not write: refused just below, no need to warn first.
            warnings.filterwarnings("ignore", message="Detected pickle protocol", category=UserWarning)
            return torch.load(path, map_location=map_location, weights_only=True, mmap=mmap)
    except pickle.UnpicklingError as error:
        calls = _unsafe_globals(path, str(error))
        if calls:
            reason = f"loading it would call {', '.join(calls)}"
        elif _looks_pickled(path):
            reason = "it is not a pickle of plain data (" + _weights_only_reason(str(error)) + ")"
        else:
            raise ArtefactError(
                f"{path}: not a complete torch.save file (of another format: it starts with "
                f"{path.read_bytes()[:12]!r}); expected {what}."
            ) from None
        raise ArtefactError(
            f"{path}: refused: {reason}, which {what} never holds (only tensors, dicts, lists, numbers and "
            "strings). It was read with torch.load(weights_only=True), so nothing in it ran; it was not written "
            "by torchrl-r2, or was changed since."
        ) from None
    except (RuntimeError, EOFError, KeyError, ValueError, OSError, IndexError) as error:
        detail = str(error).split(". ")[0].strip() or type(error).__name__
        raise ArtefactError(
            f"{path}: not a complete torch.save file (truncated, damaged or of another format: {detail}); "
            f"expected {what}."
        ) from None


def _unsafe_globals(path: Path, message: str) -> list[str]:
    """The globals the file asks for beyond plain data: torch's own scan, else its error message."""
    try:
        return list(torch.serialization.get_unsafe_globals_in_checkpoint(path))
    except Exception:  # a bare pickle, not a torch.save archive: the message names the global
        return re.findall(r"GLOBAL (\S+)", message)


def _looks_pickled(path: Path) -> bool:
    """Whether the file starts as a pickle of protocol 2 or later does (a zip archive is caught before)."""
    with open(path, "rb") as handle:
        return handle.read(1) == pickle.PROTO


def _weights_only_reason(message: str) -> str:
    lines = [line.strip() for line in message.splitlines() if line.strip()]
    specific = [line for line in lines if "Unsupported" in line or "error:" in line.lower()]
    return (specific or lines[-1:] or ["unknown"])[-1]


def check_format(data: Any, path: str | Path, *, kind: str, formats: range, what: str) -> int:
    """Check the ``{"kind", "format"}`` header of a loaded file; return its format.

    Args:
        data: What :func:`load_plain` returned.
        path (str or Path): The file, for the message.
        kind (str): The expected ``"kind"``.
        formats (range): The formats this version reads.
        what (str): What the file should be, for the message.

    Raises:
        ArtefactError: Not a dict with that kind, or a format outside ``formats`` (a newer one
            names the upgrade).

    Examples:
        >>> check_format({"kind": "torchrl_r2.policy", "format": 1}, "p.pt", kind="torchrl_r2.policy",
        ...              formats=range(1, 2), what="a policy file")
        1
        >>> check_format({"kind": "torchrl_r2.policy", "format": 7}, "p.pt", kind="torchrl_r2.policy",
        ...              formats=range(1, 2), what="a policy file")  # doctest: +NORMALIZE_WHITESPACE
        Traceback (most recent call last):
        ...
        torchrl_r2.training.safe_load.ArtefactError: p.pt: format 7 is newer than this torchrl-r2 reads (formats 1 to 1
            of a policy file); upgrade torchrl-r2 to load it.
    """
    found = data.get("kind") if isinstance(data, Mapping) else None
    if found != kind:
        got = f"kind {found!r}" if found is not None else f"a {type(data).__name__} without a 'kind' entry"
        raise ArtefactError(f"{path}: expected {what} (kind {kind!r}), got {got}.")
    version = data.get("format")
    if not isinstance(version, int) or version < formats.start:
        raise ArtefactError(f"{path}: format {version!r} is not one of {what} (this version reads {list(formats)}).")
    if version >= formats.stop:
        raise ArtefactError(
            f"{path}: format {version} is newer than this torchrl-r2 reads (formats {formats.start} to "
            f"{formats.stop - 1} of {what}); upgrade torchrl-r2 to load it."
        )
    return version


def check_tensors(saved: Any, expected: Any, path: str | Path, where: str = "") -> None:
    """Check that every tensor of ``expected`` is in ``saved`` with the same shape and dtype, and no extra one.

    Meant for a state dict read from a file before ``load_state_dict``: one error naming the
    entry instead of a deep traceback (a dtype mismatch would be cast silently). Entries that
    only ``saved`` holds under an empty ``expected`` container (an optimiser's per-parameter
    state before its first step) are not checked.

    Args:
        saved: The loaded (nested) state.
        expected: The model's own state dict, of the same nesting.
        path (str or Path): The file, for the message.
        where (str, optional): The entry's name so far. Defaults to ``""``.

    Raises:
        ArtefactError: Naming the entry, the expected shape and dtype and what came.

    Examples:
        >>> import torch
        >>> model = torch.nn.Linear(2, 3)
        >>> check_tensors(model.state_dict(), model.state_dict(), "state.pt")
        >>> check_tensors({"weight": torch.zeros(3, 4), "bias": torch.zeros(3)}, model.state_dict(),
        ...               "state.pt")  # doctest: +NORMALIZE_WHITESPACE
        Traceback (most recent call last):
        ...
        torchrl_r2.training.safe_load.ArtefactError: state.pt: 'weight' is float32 (3, 4); the model
            expects float32 (3, 2).
    """
    if isinstance(expected, torch.Tensor):
        if not isinstance(saved, torch.Tensor):
            raise ArtefactError(f"{path}: {where!r} is a {type(saved).__name__}; the model expects a tensor.")
        if saved.shape != expected.shape or saved.dtype != expected.dtype:
            raise ArtefactError(f"{path}: {where!r} is {_describe(saved)}; the model expects {_describe(expected)}.")
        return
    if not isinstance(expected, Mapping) or not expected:
        return
    if not isinstance(saved, Mapping):
        raise ArtefactError(f"{path}: {where or 'the state'!r} is a {type(saved).__name__}; expected a dict.")
    missing = [k for k in expected if k not in saved]
    extra = [k for k in saved if k not in expected]
    if missing or extra:
        raise ArtefactError(
            f"{path}: {where or 'the state'!r} does not fit the model: missing {missing[:5]}, unexpected "
            f"{extra[:5]} (a checkpoint of another model or method?)."
        )
    for key, value in expected.items():
        check_tensors(saved[key], value, path, f"{where}.{key}" if where else str(key))


def _describe(tensor: torch.Tensor) -> str:
    return f"{str(tensor.dtype).removeprefix('torch.')} {tuple(tensor.shape)}"
