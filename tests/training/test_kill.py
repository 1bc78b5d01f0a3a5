"""SIGKILL a tiny training run at random moments, resume it, and audit every checkpoint.

Each segment is a child process running ``Trainer.run`` (resumed from the run
directory after the first). The child writes a journal of every collector batch
before its frame rows enter the replay buffer: the transitions (env, action,
reward, episode) and the rows made of them, with their storage position. The
parent kills the child with SIGKILL, either at a random moment (mostly updates
and collection) or inside ``save_checkpoint``. For the
second kind, the child pauses after each step of the write and the kill lands in
one of those pauses (cycling through all the steps). After each kill the parent
loads the latest checkpoint and checks:

- it loads (else: a corrupted checkpoint);
- its counters (frames, agent steps, updates, episodes) did not move backwards;
- its replay rows are, row by row and in storage order, the ones the journals
  recorded along the line of segments that led to it (the rows of the checkpoint
  the segment resumed from, then the segment's own);
- it holds exactly the transitions collected up to it: every pair of consecutive
  frames of a stream within an episode, plus each env's newest transition, whose
  next frame the checkpoint keeps aside until the resumed run closes the episode
  with it. Any difference counts as lost or duplicated transitions.

The short version (2 kills) runs in the default suite; the long one is ``slow``, also with
``train.collection="async"`` (the collector's own process outlives its killed learner only
until it finds the pipe closed; the resumed run starts a new one).
"""

from __future__ import annotations

import collections
import json
import multiprocessing
import os
import random
import signal
import time
from pathlib import Path

import pytest
import torch

os.environ.setdefault("MUJOCO_GL", "egl")
import torchrl  # noqa: E402,F401  (torchrl before dm_control)

pytest.importorskip("dm_control")

from torchrl_r2 import R2DreamerConfig  # noqa: E402
from torchrl_r2.training import (  # noqa: E402
    CheckpointSettings,
    EvalSettings,
    LoggerSettings,
    RunConfig,
    RunEnvSettings,
    TrainSettings,
)
from torchrl_r2.training.checkpoint import load_checkpoint, resolve_checkpoint  # noqa: E402
from torchrl_r2.training.frames import TRAJ_KEY  # noqa: E402
from torchrl_r2.training.replay import make_replay_buffer, stored_rows  # noqa: E402

N = 2  # training envs
CAPACITY = 20_000  # agent steps: never wraps in these runs
COUNTERS = ("frames", "agent_steps", "updates", "episodes")
WRITE_DELAY = 0.12  # seconds added after each step of a slowed checkpoint write
# The steps of save_checkpoint, as the slowed child names them; kills inside writes cycle through them.
PHASES = (
    "started",
    "state written",
    "replay rows written",
    "replay recorded",
    "files flushed",
    "renamed",
    "latest replaced",
    "pruned",
)


def _configs(run_dir: Path, resume: bool, frames: int, memmap: bool, collection: str = "sync"):
    model = R2DreamerConfig(size="tiny", imagination_horizon=2, warmup_updates=0, lr=1e-3)
    train = RunConfig(
        env=RunEnvSettings(task="cartpole_balance", from_pixels=False, time_limit=60, num_envs=N),
        train=TrainSettings(
            steps=frames,
            steps_per_collect=5,
            batch_size=2,
            batch_length=8,
            train_ratio=4,
            replay_capacity=CAPACITY,
            replay_memmap=memmap,
            collection=collection,
            weight_sync_every=2,
        ),
        eval=EvalSettings(every=10**9, episodes=1, video_every=0),
        logger=LoggerSettings(log_every=40),
        checkpoint=CheckpointSettings(every=20, keep=2),  # a checkpoint every collection
        run_dir=str(run_dir),
        resume=str(run_dir) if resume else "",
        threads=1,
        progress=False,
    )
    return model, train


def _slow_checkpoint_writes(run_state, checkpoint_module, replay_files, marker: Path) -> None:
    """Widen the write window: sleep after each step of save_checkpoint, naming the step in ``marker``."""
    state = {"saving": False}

    def slowed(owner, name, phase, only=lambda *args: True):
        original = getattr(owner, name)

        def wrapper(*args, **kwargs):
            result = original(*args, **kwargs)
            if state["saving"] and only(*args):
                marker.write_text(phase)
                time.sleep(WRITE_DELAY)
            return result

        setattr(owner, name, wrapper)

    slowed(torch, "save", "state written", only=lambda value, path, *rest: str(path).endswith("state.pt"))
    # The new replay rows are in their files, not yet in the replay index (then: recorded).
    slowed(replay_files, "_write_rows", "replay rows written")
    slowed(replay_files, "_record", "replay recorded")
    slowed(checkpoint_module, "_fsync_tree", "files flushed")
    slowed(checkpoint_module.os, "replace", "renamed")
    slowed(checkpoint_module, "write_text_atomic", "latest replaced")
    slowed(checkpoint_module, "_prune", "pruned")
    save = run_state.save_checkpoint

    def saving(run_dir, frames, state_dict, buffer, **kwargs):
        state["saving"] = True
        marker.write_text("started")
        time.sleep(WRITE_DELAY)
        try:
            return save(run_dir, frames, state_dict, buffer, **kwargs)
        finally:
            state["saving"] = False
            marker.write_text("idle")

    run_state.save_checkpoint = saving


def _child(
    run_dir: str,
    journal: str,
    segment: int,
    resume: bool,
    frames: int,
    slow_writes: bool,
    memmap: bool,
    collection: str = "sync",
) -> None:
    """One training segment; journals every batch before it enters the replay buffer."""
    torch.set_num_threads(1)
    from torchrl_r2.training import checkpoint as checkpoint_module
    from torchrl_r2.training import replay_files, run_state
    from torchrl_r2.training import trainer as trainer_module

    run_dir, journal = Path(run_dir), Path(journal)
    trainer = trainer_module.Trainer(*_configs(run_dir, resume, frames, memmap, collection))
    stream = trainer.counters.stream

    class JournaledStream:
        """The Trainer's FrameStream, writing each batch's transitions and rows to the journal first."""

        def __getattr__(self, name):
            return getattr(stream, name)

        def __call__(self, data):
            rows = stream(data)
            position = len(trainer.buffer)
            record = {
                "position": position,
                "agent_steps": trainer.counters.agent_steps,
                "rows": _row_prints(rows),
                # (N, t): what the collector gave, env by env
                "transitions": _transition_prints(
                    torch.arange(N).unsqueeze(1).expand(N, data.shape[1]),
                    data.get("action"),
                    data.get(("next", "reward")),
                    data.get(TRAJ_KEY),
                ),
            }
            tmp = journal / f".{segment:03d}_{position:08d}.tmp"
            torch.save(record, tmp)
            os.replace(tmp, journal / f"{segment:03d}_{position:08d}.pt")
            return rows

    trainer.counters.stream = JournaledStream()
    if slow_writes:
        _slow_checkpoint_writes(run_state, checkpoint_module, replay_files, journal / f"saving_{segment:03d}")
    (journal / f"ready_{segment:03d}").touch()
    trainer.run()
    (journal / f"done_{segment:03d}").touch()


def _journal_records(journal: Path, segment: int) -> list[dict]:
    """The segment's records, in the order their rows entered replay."""
    records = [torch.load(path, weights_only=True) for path in journal.glob(f"{segment:03d}_*.pt")]
    return sorted(records, key=lambda record: record["position"])


def _row_prints(rows) -> list[tuple]:
    """One hashable fingerprint per frame row, in order."""
    table = torch.cat(
        [
            rows.get(k).reshape(rows.shape[0], -1).to(torch.float64)
            for k in ("stream", "step", "episode", "is_first", "done", "reward", "action")
        ],
        -1,
    )
    return [tuple(row) for row in table.tolist()]


def _transition_prints(stream, action, reward, episode) -> list[tuple]:
    """One hashable fingerprint per transition: env, action, reward, episode."""
    table = torch.cat(
        [stream.reshape(-1, 1), action.reshape(stream.numel(), -1), reward.reshape(-1, 1), episode.reshape(-1, 1)], -1
    )
    return [tuple(row) for row in table.to(torch.float64).tolist()]


def _replayed_transitions(rows, pending) -> list[tuple]:
    """The transitions a checkpoint holds: consecutive frames of a stream within an episode, plus the
    newest transition of each env whose next frame is still pending (open)."""
    prints = []
    for env in range(N):
        mine = rows[rows.get("stream") == env]
        inside = ~mine.get("is_first")[1:].reshape(-1)  # frame i -> i + 1 is a transition
        prints += _transition_prints(
            torch.full((int(inside.sum()),), env),
            mine.get("action")[:-1][inside],
            mine.get("reward")[1:][inside],
            mine.get("episode")[:-1][inside],
        )
        if pending is not None and pending["open"][env]:
            prints += _transition_prints(
                torch.tensor([env]), mine.get("action")[-1:], pending["reward"][env], mine.get("episode")[-1:]
            )
    return prints


class _Audit:
    """The parent's view: expected replay rows and transitions of the latest checkpoint, and the tallies."""

    def __init__(self, run_dir: Path, journal: Path):
        self.run_dir, self.journal = run_dir, journal
        self.rows: list[tuple] = []  # rows of the latest checkpoint, in storage order
        self.transitions: list[tuple] = []  # transitions collected up to it
        self.counters = dict.fromkeys(COUNTERS, 0)
        self.tally = collections.Counter()

    def check(self, segment: int) -> dict:
        """Load the latest checkpoint after ``segment`` ended and compare it with the journals."""
        buffer = make_replay_buffer(CAPACITY, 9)
        try:
            resolve_checkpoint(self.run_dir)
            state = load_checkpoint(self.run_dir, buffer)
        except Exception:
            self.tally["checkpoints_corrupted"] += 1
            raise
        self.tally["checkpoints_loaded"] += 1
        counters = state["counters"]
        backwards = [k for k in COUNTERS if counters[k] < self.counters[k]]
        self.tally["counters_backwards"] += len(backwards)
        stored = stored_rows(buffer)
        rows, transitions = self._expected(segment, len(stored), counters["agent_steps"])
        have = _row_prints(stored)
        self.tally["rows_compared"] += len(rows)
        self.tally["rows_out_of_place"] += int(have != rows)
        self.tally["length_mismatch"] += int(len(have) != len(rows))
        pending = state["counters"]["stream"]["pending"]
        want = collections.Counter(transitions)
        held = collections.Counter(_replayed_transitions(stored, pending))
        self.tally["transitions_compared"] += sum(want.values())
        self.tally["final_replay_rows"] = len(have)
        self.tally["transitions_lost"] += sum((want - held).values())
        self.tally["transitions_duplicated"] += sum((held - want).values())
        self.rows, self.transitions = rows, transitions
        self.counters = {k: counters[k] for k in COUNTERS}
        return counters

    def _expected(self, segment: int, length: int, agent_steps: int) -> tuple[list, list]:
        rows, transitions = list(self.rows), list(self.transitions)
        for record in _journal_records(self.journal, segment):
            if record["position"] >= length:
                break  # written after the checkpoint
            if record["position"] != len(rows):  # the journal has a hole: count the rows as lost
                self.tally["journal_gaps"] += 1
                break
            rows += record["rows"]
            transitions += record["transitions"]
        if agent_steps != self.counters["agent_steps"] + (len(transitions) - len(self.transitions)):
            self.tally["journal_gaps"] += 1
        return rows, transitions


def _wait_for(path: Path, process, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists():
            return True
        if not process.is_alive():
            return False
        time.sleep(0.01)
    return False


def _kill_and_resume(
    tmp_path: Path, kills: int, seed: int, method: str, memmap: bool = False, collection: str = "sync"
) -> dict:
    rng = random.Random(seed)
    run_dir, journal = tmp_path / "run", tmp_path / "journal"
    journal.mkdir()
    context = multiprocessing.get_context(method)
    audit = _Audit(run_dir, journal)
    phases = collections.Counter()
    for segment in range(kills + 1):
        final = segment == kills
        during_write = not final and (segment % 2 == 1)
        # The last segment finishes a few collections after the latest checkpoint.
        frames = audit.counters["frames"] + 60 if final else 10**7
        process = context.Process(
            target=_child,
            args=(str(run_dir), str(journal), segment, segment > 0, frames, during_write, memmap, collection),
        )
        process.start()
        assert _wait_for(journal / f"ready_{segment:03d}", process, 120), f"segment {segment} did not start"
        if final:
            process.join(180)
            assert process.exitcode == 0 and (journal / f"done_{segment:03d}").exists()
        else:
            if segment == 0 or not during_write:
                # Random moment: mostly collection and updates, sometimes a checkpoint.
                if segment == 0:
                    _wait_for(run_dir / "checkpoints" / "latest", process, 120)
                time.sleep(rng.uniform(0.5, 4.0))
                phases["random moment"] += 1
            else:
                # Kill right after one step of save_checkpoint, in the pause the child takes there.
                # The default suite's one kill inside a write lands between new replay rows and their record.
                phase = PHASES[(segment // 2 + 2) % len(PHASES)]
                marker = journal / f"saving_{segment:03d}"
                while process.is_alive() and not (marker.exists() and marker.read_text() == phase):
                    time.sleep(0.002)
                time.sleep(rng.uniform(0.0, 0.5 * WRITE_DELAY))
                phases[f"checkpoint write, after: {marker.read_text()}"] += 1
            assert process.is_alive(), f"segment {segment} ended before it was killed"
            os.kill(process.pid, signal.SIGKILL)
            process.join(30)
            assert process.exitcode == -signal.SIGKILL
            audit.tally["kills_survived"] += 1
        counters = audit.check(segment)
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["frames"] == counters["frames"] >= frames
    return {
        **audit.tally,
        "final_frames": counters["frames"],
        "final_updates": counters["updates"],
        "kill_moments": dict(phases),
    }


def _assert_clean(report: dict, kills: int) -> None:
    assert report["kills_survived"] == kills
    for key in (
        "checkpoints_corrupted",
        "counters_backwards",
        "transitions_lost",
        "transitions_duplicated",
        "rows_out_of_place",
        "length_mismatch",
        "journal_gaps",
    ):
        assert report.get(key, 0) == 0, (key, report)
    assert report["checkpoints_loaded"] == kills + 1 and report["final_replay_rows"] > 0
    assert report["transitions_compared"] > 0


def test_kill_twice_and_resume(tmp_path):
    report = _kill_and_resume(tmp_path, kills=2, seed=0, method="fork")
    _assert_clean(report, kills=2)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("memmap", "collection"),
    [(False, "sync"), (True, "sync"), (False, "async")],
    ids=["memory replay", "memmap replay", "async collection"],
)
def test_kill_many_times_and_resume(tmp_path, memmap, collection):
    kills = int(os.environ.get("TORCHRL_R2_KILLS", str(2 * len(PHASES))))  # one kill inside each write step
    seed = int(os.environ.get("TORCHRL_R2_KILL_SEED", "1"))
    report = _kill_and_resume(tmp_path, kills=kills, seed=seed, method="spawn", memmap=memmap, collection=collection)
    report["replay_memmap"], report["collection"] = memmap, collection
    print("kill test:", json.dumps(report))
    out = os.environ.get("TORCHRL_R2_KILL_REPORT")
    if out:
        with open(out, "a") as handle:
            handle.write(json.dumps(report) + "\n")
    _assert_clean(report, kills=kills)
