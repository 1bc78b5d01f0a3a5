"""Sequence replay on TorchRL's ``TensorDictReplayBuffer`` + ``SliceSampler``.

Storage is two-dimensional, ``[capacity / num_envs, num_envs]``: one column per
training env, one row per agent step, so each column is one stream and slices
never mix envs. Slices stay within one episode (``("collector", "traj_ids")``).
Only the entries the learner reads are stored (uint8 pixels once, under
``"next"``); see :func:`stored_keys`.

A slice starts from the latent stored in its first row: the acting-time
posterior, or the training-time posterior written back by :func:`write_back`
(``latent_write_back=True``). ``is_init`` marks real episode starts only.
"""
from __future__ import annotations

from pathlib import Path

import torch
from tensordict import TensorDictBase
from torchrl.data import LazyMemmapStorage, LazyTensorStorage, SliceSampler, TensorDictReplayBuffer

__all__ = ["make_replay_buffer", "sample_sequences", "stored_keys", "write_back"]

TRAJ_KEY = ("collector", "traj_ids")


def stored_keys(observation_key: str) -> list:
    """The entries a transition keeps in replay."""
    return [
        "state",
        "belief",
        "action",
        "is_init",
        TRAJ_KEY,
        ("next", observation_key),
        ("next", "reward"),
        ("next", "done"),
        ("next", "terminated"),
        ("next", "truncated"),
    ]



def make_replay_buffer(
    capacity: int,
    num_envs: int,
    batch_length: int,
    *,
    memmap_dir: str | Path | None = None,
) -> TensorDictReplayBuffer:
    """Build the sequence replay buffer.

    Args:
        capacity (int): Agent steps kept over all envs.
        num_envs (int): Columns of the storage (one per env).
        batch_length (int): Steps per sequence ``T``.
        memmap_dir (str or Path, optional): Use a ``LazyMemmapStorage`` there.

    Returns:
        A buffer of ``[T]``-step slices; :func:`sample_sequences` draws ``[B, T]``
        batches from it.

    Examples:
        >>> from torchrl_r2.training.replay import make_replay_buffer
        >>> rb = make_replay_buffer(1000, num_envs=2, batch_length=8)
        >>> rb.sampler.slice_len
        8
    """
    rows = capacity // num_envs * num_envs
    storage = (
        LazyMemmapStorage(rows, scratch_dir=str(memmap_dir), ndim=2, existsok=True)
        if memmap_dir is not None
        else LazyTensorStorage(rows, ndim=2)
    )
    sampler = SliceSampler(
        slice_len=batch_length,
        traj_key=TRAJ_KEY,
        strict_length=True,
        init_key=None,  # keep the stored is_init: real episode starts only
        truncated_key=None,  # do not mark slice ends as done/truncated
    )
    return TensorDictReplayBuffer(storage=storage, sampler=sampler)


def sample_sequences(
    buffer: TensorDictReplayBuffer, batch_size: int, batch_length: int, device: torch.device | str
) -> tuple[TensorDictBase, tuple[torch.Tensor, ...]]:
    """Sample ``B`` slices of ``T`` steps as a ``[B, T]`` TensorDict and their storage indices."""
    flat, info = buffer.sample(batch_size * batch_length, return_info=True)
    # (B*T,) -> (B, T)
    batch = flat.reshape(batch_size, batch_length).to(device, non_blocking=True)
    index = tuple(i.reshape(batch_size, batch_length) for i in info["index"])
    return batch, index


@torch.no_grad()
def write_back(buffer: TensorDictReplayBuffer, batch: TensorDictBase, index: tuple[torch.Tensor, ...]) -> None:
    """Store the training posterior as the start latent of the following rows.

    ``batch["replay_context"]`` row ``t`` holds the posterior after observation
    ``t + 1``, which is the latent stored at the root of row ``t + 1``; rows
    ``1 .. T-1`` of each slice receive it (no write leaves the slice, so nothing
    is written across the storage cursor). Overlapping slices: the last write wins.
    """
    context = batch.get("replay_context")
    # (B*(T-1),) storage indices of rows 1..T-1, one tensor per storage dim
    target = tuple(i[:, 1:].reshape(-1) for i in index)
    # TorchRL has no public partial-entry write; the backing TensorDict takes
    # in-place indexed assignment (memory and memmap storages alike).
    stored = buffer.storage._storage
    for key in ("state", "belief"):
        # (B, T, F) -> (B*(T-1), F)
        value = context.get(key)[:, :-1]
        column = stored.get(key)
        column[target] = value.reshape(-1, value.shape[-1]).to(column.device, column.dtype)
