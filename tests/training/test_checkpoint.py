from __future__ import annotations

import json
import logging
import os
import pickle

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from torchrl_r2.training import checkpoint, replay_files
from torchrl_r2.training.checkpoint import load_checkpoint, load_checkpoint_state, resolve_checkpoint, save_checkpoint
from torchrl_r2.training.replay import make_replay_buffer, stored_rows
from torchrl_r2.training.safe_load import ArtefactError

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
    # Between writing the new rows and recording them in the replay index.
    "replay rows written": (lambda mp, buffer: _after(replay_files, "_write_rows", mp), False),
    "replay recorded": (lambda mp, buffer: _after(replay_files, "_record", mp), False),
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


def _rows(first: int, count: int) -> TensorDict:
    """Frame-like rows numbered ``first`` ...: a value, a latent (rewritten by write-back) and a step."""
    step = torch.arange(first, first + count)
    return TensorDict({"x": step.float(), "state": torch.zeros(count, 2), "step": step}, [count])


def _replay_files(directory) -> dict:
    return {p.name: p for p in (directory / "replay").glob("rows_*.pt")}


class TestIncrementalReplay:
    def test_a_checkpoint_writes_only_the_rows_added_since_the_previous_one(self, tmp_path):
        buffer = _buffer()  # capacity 40
        buffer.extend(_rows(0, 30))
        first = save_checkpoint(tmp_path, 30, {"frames": 30}, buffer)
        buffer.extend(_rows(30, 20))  # 50 rows: 0 to 9 overwritten, the cursor at index 10
        second = save_checkpoint(tmp_path, 50, {"frames": 50}, buffer, previous=first)
        old, new = _replay_files(first), _replay_files(second)
        assert sorted(new) == ["rows_000000000000.pt", "rows_000000000030.pt"]
        assert new["rows_000000000000.pt"].stat().st_ino == old["rows_000000000000.pt"].stat().st_ino  # linked
        assert torch.load(new["rows_000000000030.pt"], weights_only=True)["rows"]["step"].tolist() == list(
            range(30, 50)
        )
        # Pruned down to the newest checkpoint, it still loads: same rows at the same indices, same cursor.
        third = save_checkpoint(tmp_path, 50, {"frames": 50}, buffer, previous=second, keep=1)
        assert not first.exists() and not second.exists()
        loaded = _buffer()
        load_checkpoint(third, loaded)
        assert (loaded.write_count, len(loaded)) == (50, 40)
        for key in ("x", "state", "step"):
            torch.testing.assert_close(stored_rows(loaded).get(key), stored_rows(buffer).get(key))
        # Both go on identically: the next rows overwrite the same (oldest) indices.
        for each in (buffer, loaded):
            each.extend(_rows(50, 5))
        torch.testing.assert_close(stored_rows(loaded).get("step"), stored_rows(buffer).get("step"))

    def test_files_whose_rows_left_the_ring_are_not_linked(self, tmp_path, monkeypatch):
        monkeypatch.setattr(replay_files, "ROWS_FILE_BYTES", 10 * 20)  # 10 rows of 20 bytes per file
        buffer = _buffer()
        buffer.extend(_rows(0, 40))
        first = save_checkpoint(tmp_path, 40, {}, buffer)
        assert len(_replay_files(first)) == 4
        buffer.extend(_rows(40, 25))  # rows 25 to 64 are held: the files of rows 0-9 and 10-19 are gone
        second = save_checkpoint(tmp_path, 65, {}, buffer, previous=first)
        assert sorted(_replay_files(second)) == [f"rows_{n:012d}.pt" for n in (20, 30, 40, 50, 60)]
        loaded = _buffer()
        load_checkpoint(second, loaded)
        assert sorted(stored_rows(loaded).get("step").tolist()) == list(range(25, 65))

    def test_written_back_latents_of_saved_rows_are_not_written_again(self, tmp_path):
        buffer = _buffer()
        buffer.extend(_rows(0, 10))
        first = save_checkpoint(tmp_path, 10, {}, buffer)
        stored_rows(buffer).get("state")[3] = 7.0  # a write-back into a saved row
        second = save_checkpoint(tmp_path, 10, {}, buffer, previous=first)
        loaded = _buffer()
        load_checkpoint(second, loaded)
        assert stored_rows(loaded).get("state")[3].tolist() == [0.0, 0.0]  # as first saved (as DreamerV3)

    def test_a_previous_checkpoint_of_other_rows_is_refused(self, tmp_path):
        other = _buffer()
        other.extend(_rows(100, 10))
        foreign = save_checkpoint(tmp_path / "other", 10, {}, other)
        buffer = _buffer()
        buffer.extend(_rows(0, 12))
        with pytest.raises(ValueError, match=r"holds other rows than this buffer \(row 9, entry 'x' differs\)"):
            save_checkpoint(tmp_path, 12, {}, buffer, previous=foreign)
        small = _buffer()
        small.extend(_rows(0, 5))
        with pytest.raises(ValueError, match="holds 12 rows .* this buffer has 5 rows"):
            save_checkpoint(tmp_path, 5, {}, small, previous=save_checkpoint(tmp_path, 12, {}, buffer))


class _Hostile:
    """Unpickled, it would create ``marker``: what a tampered checkpoint could do."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def _legacy_checkpoint(run, buffer, state: dict) -> None:
    """A checkpoint as torchrl-r2 wrote it before format 2: a pickled state (numpy's RNG array) and ``dumps``."""
    directory = run / "checkpoints" / "step_0000000010"
    directory.mkdir(parents=True)
    torch.save(state, directory / "state.pt")
    buffer.dumps(directory / "replay")
    (run / "checkpoints" / "latest").write_text(directory.name)


class TestUntrustedFiles:
    """Loading never runs code, and a bad file gives one error naming it and what was expected."""

    @pytest.fixture
    def run(self, tmp_path):
        save_checkpoint(tmp_path, 6, {"frames": 6}, _filled(3))
        return tmp_path

    def _state_file(self, run):
        return resolve_checkpoint(run) / "state.pt"

    @pytest.mark.parametrize("writer", ["torch.save", "pickle.dump"])
    def test_a_state_that_would_run_code_is_refused_and_never_runs(self, run, tmp_path, writer):
        marker = tmp_path / "marker"
        hostile = {"kind": "torchrl_r2.checkpoint", "format": 2, "state": {"frames": _Hostile(marker)}}
        if writer == "torch.save":
            torch.save(hostile, self._state_file(run))
        else:
            self._state_file(run).write_bytes(pickle.dumps(hostile))
        for load in (lambda: load_checkpoint(run, _buffer()), lambda: load_checkpoint_state(run)):
            with pytest.raises(ArtefactError, match=r"state\.pt: refused: .*nothing in it ran") as error:
                load()
            assert ("posix.system" in str(error.value)) == (writer == "torch.save")
        assert not marker.exists()

    def test_a_replay_file_that_would_run_code_is_refused(self, run, tmp_path):
        marker = tmp_path / "marker"
        (rows,) = (resolve_checkpoint(run) / "replay").glob("rows_*.pt")
        torch.save({"kind": "torchrl_r2.replay", "format": 1, "first": 0, "rows": {"x": _Hostile(marker)}}, rows)
        with pytest.raises(ArtefactError, match=r"rows_000000000000\.pt: refused: loading it would call posix.system"):
            load_checkpoint(run, _buffer())
        assert not marker.exists()

    def test_a_truncated_state(self, run):
        path = self._state_file(run)
        path.write_bytes(path.read_bytes()[:100])
        with pytest.raises(
            ArtefactError,
            match=r"state\.pt: not a complete torch\.save file \(truncated, damaged .*"
            r"expected a torchrl-r2 checkpoint's state\.pt",
        ):
            load_checkpoint(run, _buffer())

    @pytest.mark.parametrize(
        ("content", "found"),
        [
            ("text", r"not a complete torch\.save file"),
            ("npz", r"not a complete torch\.save file"),
            (
                "policy",
                r"expected a torchrl-r2 checkpoint's state\.pt \(kind 'torchrl_r2.checkpoint'\), got kind "
                r"'torchrl_r2.policy'",
            ),
            ("tensor", r"expected .*, got a Tensor without a 'kind' entry"),
        ],
    )
    def test_a_file_of_another_format(self, run, content, found):
        path = self._state_file(run)
        if content == "text":
            path.write_text('{"frames": 6}\n')
        elif content == "npz":
            with open(path, "wb") as handle:
                np.savez(handle, frames=np.arange(3))
        else:
            torch.save({"kind": "torchrl_r2.policy", "format": 1} if content == "policy" else torch.ones(2), path)
        with pytest.raises(ArtefactError, match=str(path).replace(".", r"\.") + ": " + found):
            load_checkpoint_state(run)

    def test_a_newer_format(self, run):
        torch.save({"kind": "torchrl_r2.checkpoint", "format": 3, "state": {}}, self._state_file(run))
        with pytest.raises(
            ArtefactError,
            match=r"format 3 is newer than this torchrl-r2 reads \(formats 2 to 2 .*"
            r"upgrade torchrl-r2",
        ):
            load_checkpoint_state(run)

    def test_a_replay_index_naming_missing_rows(self, run):
        index = resolve_checkpoint(run) / "replay" / "index.json"
        data = json.loads(index.read_text())
        data["rows"] += 4
        index.write_text(json.dumps(data))
        with pytest.raises(ArtefactError, match=r"index\.json: its files end at row 6; expected 10"):
            load_checkpoint(run, _buffer())

    def test_only_plain_data_is_written(self, tmp_path):
        with pytest.raises(TypeError, match=r"state\['history'\]\[0\] is a ndarray, not a tensor or plain data"):
            save_checkpoint(tmp_path, 1, {"history": [np.zeros(2)]}, _filled(2))
        assert not (tmp_path / "checkpoints" / "latest").exists()

    def test_a_checkpoint_of_the_previous_format_loads_without_running_code(self, tmp_path):
        np.random.seed(5)
        legacy = {
            "agent": {"w": torch.ones(2)},
            "counters": {"frames": 10},
            "rng": {
                "python": checkpoint.random.getstate(),
                "numpy": np.random.get_state(),
                "torch": torch.get_rng_state(),
            },
        }
        expected = np.random.rand(3)
        buffer = _buffer()
        buffer.extend(_rows(0, 50))  # wrapped: the cursor at index 10
        _legacy_checkpoint(tmp_path, buffer, legacy)
        loaded = _buffer()
        state = load_checkpoint(tmp_path, loaded)
        assert state["counters"] == {"frames": 10} and isinstance(state["rng"]["numpy"]["state"]["key"], torch.Tensor)
        checkpoint.set_rng_state(state["rng"])
        np.testing.assert_array_equal(np.random.rand(3), expected)
        assert (loaded.write_count, len(loaded)) == (50, 40)
        torch.testing.assert_close(stored_rows(loaded).get("step"), stored_rows(buffer).get("step"))
        # The resumed run's next checkpoint is of the current format, all rows written.
        resumed = save_checkpoint(tmp_path, 20, state, loaded, previous=resolve_checkpoint(tmp_path))
        assert torch.load(resumed / "state.pt", weights_only=True)["format"] == checkpoint.CHECKPOINT_FORMAT
        assert json.loads((resumed / "replay" / "index.json").read_text())["files"] == [
            ["rows_000000000010.pt", 10, 40]
        ]
