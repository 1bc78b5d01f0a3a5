from __future__ import annotations

import logging

import pytest
import torch
from tensordict import TensorDict

from torchrl_r2.training import checkpoint
from torchrl_r2.training.checkpoint import load_checkpoint, resolve_checkpoint, save_checkpoint
from torchrl_r2.training.replay import make_replay_buffer, stored_rows

N = 2


def _buffer():
    return make_replay_buffer(40, slice_length=4)


def _filled(rows: int, offset: float = 0.0):
    buffer = _buffer()
    # (N * rows,): env n, step t holds offset + 100 n + t, written env by env
    values = offset + 100 * torch.arange(N).unsqueeze(1) + torch.arange(rows)
    buffer.extend(TensorDict({"x": values.float().reshape(-1)}, [N * rows]))
    return buffer


def _content(path) -> tuple[dict, torch.Tensor]:
    buffer = _buffer()
    state = load_checkpoint(path, buffer)
    return state, stored_rows(buffer).get("x").clone()


def _names(run) -> list[str]:
    return sorted(p.name for p in (run / "checkpoints").iterdir())


class _Crash(Exception):
    """Stands for the process dying at that point."""


def _after(owner, name: str, monkeypatch, only_if=lambda *args: True) -> None:
    """Make ``owner.name`` do its work, then crash."""
    original = getattr(owner, name)

    def crashing(*args, **kwargs):
        original(*args, **kwargs)
        if only_if(*args):
            raise _Crash

    monkeypatch.setattr(owner, name, crashing)


# Every step of save_checkpoint after which a process can die, and whether the new
# checkpoint is already the latest one there.
_CRASH_POINTS = {
    "state written": (lambda mp, buffer: _after(torch, "save", mp), False),
    "replay written": (lambda mp, buffer: _after(buffer, "dumps", mp), False),
    "files flushed": (lambda mp, buffer: _after(checkpoint, "_fsync_tree", mp), False),
    "renamed into place": (
        lambda mp, buffer: _after(checkpoint.os, "replace", mp, lambda src, dst: ".tmp_step" in str(src)),
        False,
    ),
    "latest replaced": (lambda mp, buffer: _after(checkpoint, "write_text_atomic", mp), True),
    "half pruned": (
        lambda mp, buffer: _after(checkpoint.shutil, "rmtree", mp, lambda path, **kw: "/step_" in str(path)),
        True,
    ),
}


class TestSaveCheckpoint:
    def test_round_trip(self, tmp_path):
        path = save_checkpoint(tmp_path, 6, {"frames": 6}, _filled(3))
        state, content = _content(tmp_path)
        assert path.name == "step_0000000006" and state == {"frames": 6}
        torch.testing.assert_close(content, stored_rows(_filled(3)).get("x"))
        assert _names(tmp_path) == ["latest", "step_0000000006"]

    def test_same_frames_never_replace_the_latest(self, tmp_path):
        save_checkpoint(tmp_path, 6, {"v": 1}, _filled(3))
        second = save_checkpoint(tmp_path, 6, {"v": 2}, _filled(3, 0.5))
        assert second.name == "step_0000000006.1"
        assert _content(tmp_path)[0] == {"v": 2}
        assert _content(tmp_path / "checkpoints" / "step_0000000006")[0] == {"v": 1}

    def test_prunes_old_and_abandoned_checkpoints(self, tmp_path):
        for frames in (10, 20, 30, 40):
            save_checkpoint(tmp_path, frames, {"frames": frames}, _filled(2), keep=2)
        assert _names(tmp_path) == ["latest", "step_0000000030", "step_0000000040"]
        (tmp_path / "checkpoints" / ".tmp_step_0000000050").mkdir()  # left by a killed writer
        # A run resumed from frame 30 writes frame 35: 40 belongs to the abandoned future. It is
        # moved aside (someone's data), out of resume's reach, not deleted.
        save_checkpoint(tmp_path, 35, {"frames": 35}, _filled(2), keep=2)
        assert _names(tmp_path) == ["abandoned", "latest", "step_0000000030", "step_0000000035"]
        abandoned = tmp_path / "checkpoints" / "abandoned" / "step_0000000040"
        assert _content(abandoned)[0] == {"frames": 40}
        assert resolve_checkpoint(tmp_path).name == "step_0000000035"
        save_checkpoint(tmp_path, 36, {"frames": 36}, _filled(2), keep=1)
        assert _names(tmp_path) == ["abandoned", "latest", "step_0000000036"]
        # A second abandoned 40 does not overwrite the first.
        save_checkpoint(tmp_path, 40, {"frames": 40}, _filled(2), keep=1)
        save_checkpoint(tmp_path, 37, {"frames": 37}, _filled(2), keep=1)
        assert sorted(p.name for p in abandoned.parent.iterdir()) == ["step_0000000040", "step_0000000040-1"]
        with pytest.raises(ValueError, match="keep must be >= 1, got 0"):
            save_checkpoint(tmp_path, 37, {}, _filled(2), keep=0)

    @pytest.mark.parametrize("point", sorted(_CRASH_POINTS))
    def test_a_crash_at_any_step_leaves_a_loadable_checkpoint(self, point, tmp_path, monkeypatch):
        save_checkpoint(tmp_path, 10, {"frames": 10}, _filled(2), keep=1)
        install, published = _CRASH_POINTS[point]
        buffer = _filled(4, 0.25)
        install(monkeypatch, buffer)
        with pytest.raises(_Crash):
            save_checkpoint(tmp_path, 20, {"frames": 20}, buffer, keep=1)
        monkeypatch.undo()
        state, content = _content(tmp_path)
        expected = buffer if published else _filled(2)
        assert state == {"frames": 20 if published else 10}
        torch.testing.assert_close(content, stored_rows(expected).get("x"))
        # The next checkpoint cleans up whatever the crash left.
        save_checkpoint(tmp_path, 30, {"frames": 30}, _filled(2), keep=1)
        assert _names(tmp_path) == ["latest", "step_0000000030"]

    def test_fallback_when_latest_is_damaged(self, tmp_path, caplog):
        save_checkpoint(tmp_path, 10, {"frames": 10}, _filled(2))
        save_checkpoint(tmp_path, 20, {"frames": 20}, _filled(2))
        (tmp_path / "checkpoints" / "latest").write_text("step_0000000099")
        with caplog.at_level(logging.WARNING, logger="torchrl_r2.training.checkpoint"):
            assert resolve_checkpoint(tmp_path).name == "step_0000000020"
        assert "does not name a complete checkpoint" in caplog.text
        with pytest.raises(FileNotFoundError, match="no checkpoint there"):
            resolve_checkpoint(tmp_path / "elsewhere")
