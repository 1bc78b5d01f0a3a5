"""Sequence replay on TorchRL's ``TensorDictReplayBuffer`` + ``SliceSampler``, as the authors sample it.

The storage is one-dimensional and holds frame rows
(:mod:`torchrl_r2.training.frames`) in the order they were written; rows of
different envs interleave. The sampler reconstructs each env's stream from the
``"stream"`` and ``"step"`` entries (``SliceSampler(fragmented=True)``), so a
stream can grow by any number of rows per write. A slice is ``T + 1``
consecutive rows of one trajectory:

- ``slices="stream"`` (the authors'): the trajectory is the env's whole stream,
  so slices run across episode ends and the RSSM restarts inside them at each
  episode's first frame (at paper settings about 13 % of DMC slices hold one).
  The env is drawn uniformly, then the start within it.
- ``slices="episode"``: the trajectory is one episode (TorchRL's usual choice).

:func:`sample_rows` draws ``[B, T + 1]`` rows, :func:`~torchrl_r2.training.frames.learner_batch`
turns them into the learner's ``[B, T]`` batch, and :func:`write_back` stores the
training posterior of each step with the frame it follows (``latent_write_back``,
as the authors' current code), so later slices that start there begin from it.
"""

from __future__ import annotations

from pathlib import Path

import torch
from tensordict import TensorDictBase
from torchrl.data import LazyMemmapStorage, LazyTensorStorage, SliceSampler, TensorDictReplayBuffer

__all__ = [
    "SLICES",
    "WRITTEN_BACK",
    "make_replay_buffer",
    "replay_device",
    "sample_rows",
    "stored_rows",
    "write_back",
]

#: ``make_replay_buffer(slices=...)`` values and the row entry naming their trajectories.
SLICES = {"stream": "stream", "episode": "episode"}
#: The row entries :func:`write_back` rewrites after the row was stored; every other entry never changes.
WRITTEN_BACK = ("state", "belief")


def make_replay_buffer(
    capacity: int,
    slice_length: int,
    *,
    slices: str = "stream",
    memmap_dir: str | Path | None = None,
    device: torch.device | str = "cpu",
) -> TensorDictReplayBuffer:
    """Build the frame-row replay buffer.

    Args:
        capacity (int): Rows (frames, over all envs) kept; the oldest are
            overwritten first.
        slice_length (int): Rows per slice, ``T + 1`` for a ``[B, T]`` learner batch.
        slices (str, optional): ``"stream"`` (across episodes, the authors') or
            ``"episode"``; see the module docstring. Defaults to ``"stream"``.
        memmap_dir (str or Path, optional): Use a ``LazyMemmapStorage`` there.
        device (torch.device or str, optional): Where the storage lives
            (``train.replay_device``): ``"cpu"``, or the learner's CUDA device, as the
            authors keep replay, so that sampled slices need no host-to-device copy.
            Pixels stay uint8 there. Defaults to ``"cpu"``.

    Returns:
        A buffer whose :func:`sample_rows` draws ``[B, slice_length]`` slices.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> rb = make_replay_buffer(100, slice_length=3)
        >>> rows = TensorDict({"stream": torch.tensor([0, 1, 0, 1, 0, 1]), "step": torch.tensor([0, 0, 1, 1, 2, 2]),
        ...                    "episode": torch.tensor([0, 1, 0, 1, 0, 1]), "x": torch.arange(6)}, [6])
        >>> _ = rb.extend(rows)  # two envs, written interleaved
        >>> _ = torch.manual_seed(0)
        >>> sample, _ = sample_rows(rb, 32, 3)
        >>> sorted(set(map(tuple, sample["x"].tolist())))  # each slice follows one env's stream
        [(0, 2, 4), (1, 3, 5)]
    """
    if slices not in SLICES:
        raise ValueError(f"slices={slices!r} is unknown; choose one of {tuple(SLICES)}.")
    if slice_length < 2:
        raise ValueError(f"slice_length must be >= 2 (a context row and a step), got {slice_length}.")
    device = torch.device(device)
    if memmap_dir is not None and device.type != "cpu":
        raise ValueError(f"a memory-mapped replay lives on disk: device must be 'cpu', got {str(device)!r}.")
    storage = (
        LazyMemmapStorage(capacity, scratch_dir=str(memmap_dir), existsok=True)
        if memmap_dir is not None
        else LazyTensorStorage(capacity, device=device)
    )
    sampler = SliceSampler(
        slice_len=slice_length,
        traj_key=SLICES[slices],
        step_key="step",
        fragmented=True,  # rows of one stream are not adjacent in storage
        strict_length=True,
        init_key=None,  # keep the stored flags: the learner batch places the resets
        truncated_key=None,  # slice ends are not episode ends
    )
    return TensorDictReplayBuffer(storage=storage, sampler=sampler)


def sample_rows(
    buffer: TensorDictReplayBuffer, batch_size: int, slice_length: int
) -> tuple[TensorDictBase, torch.Tensor]:
    """Sample ``B`` slices of ``slice_length`` rows and their storage indices.

    Returns:
        ``(rows, index)``: a ``[B, slice_length]`` TensorDict (on the storage's
        device) and the ``(B, slice_length)`` int64 storage index of each row.
    """
    flat, info = buffer.sample(batch_size * slice_length, return_info=True)
    (index,) = info["index"]  # one-dimensional storage
    return flat.reshape(batch_size, slice_length), index.reshape(batch_size, slice_length)


def stored_rows(buffer: TensorDictReplayBuffer) -> TensorDictBase:
    """The written rows of ``buffer`` as a view of its storage, in storage order (no copy).

    Writing into a tensor of the result writes the buffer: :func:`write_back` uses
    it, and it does not count as a write for the sampler (which only reads the
    ``"stream"``, ``"step"`` and ``"episode"`` entries, never rewritten).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> rb = make_replay_buffer(10, slice_length=2)
        >>> _ = rb.extend(TensorDict({"x": torch.arange(3)}, [3]))
        >>> stored_rows(rb)["x"].tolist()
        [0, 1, 2]
    """
    return buffer.storage[:]


@torch.no_grad()
def write_back(buffer: TensorDictReplayBuffer, batch: TensorDictBase, index: torch.Tensor) -> None:
    """Store each step's training posterior with the frame it encoded.

    ``batch["replay_context"]`` row ``t`` (``[B, T]``) is the posterior after frame
    ``t + 1`` of the slice, which is what row ``t + 1`` stores as its latent; every
    data row of the slice receives it, the context row keeps its own. Overlapping
    slices: the last write wins.

    Args:
        buffer (TensorDictReplayBuffer): The buffer the slices came from.
        batch (TensorDictBase): The ``[B, T]`` learner batch after the update.
        index (torch.Tensor): ``(B, T + 1)`` storage indices from :func:`sample_rows`.
    """
    context = batch.get("replay_context")
    # (B*T,) storage indices of rows 1..T
    target = index[:, 1:].reshape(-1)
    stored = stored_rows(buffer)
    for key in WRITTEN_BACK:
        # (B, T, F) -> (B*T, F)
        value = context.get(key)
        column = stored.get(key)
        column[target.to(column.device)] = value.reshape(-1, value.shape[-1]).to(column.device, column.dtype)


def replay_device(replay: str, learner: str) -> torch.device:
    """The device replay lives on (``train.replay_device``): a bare ``"cuda"`` means the learner's CUDA device.

    Args:
        replay (str): ``train.replay_device``, e.g. ``"cpu"``, ``"cuda"`` or ``"cuda:1"``.
        learner (str): ``train.device``.

    Examples:
        >>> replay_device("cuda", "cuda:1"), replay_device("cpu", "cuda:1")
        (device(type='cuda', index=1), device(type='cpu'))
    """
    device = torch.device(replay)
    return torch.device(learner) if device.type != "cpu" and device.index is None else device
