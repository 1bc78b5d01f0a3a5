"""Schedules and run counters: due dates, and the checkpoint's "counters" layout saved and restored in one place."""

from __future__ import annotations

import pytest
import torch

from run_configs import train_config
from torchrl_r2.training import CheckpointSettings, EvalSettings, LoggerSettings, RunConfig
from torchrl_r2.training.frames import FrameStream
from torchrl_r2.training.guard import NonFiniteGuard
from torchrl_r2.training.progress import Every, RunCounters, Schedules


def _counters(**train) -> RunCounters:
    config = train_config(num_envs=2, **train)
    return RunCounters(Schedules.from_config(config), FrameStream(config.env.num_envs, "observation"), NonFiniteGuard())


class TestEvery:
    def test_due_from_next_and_moved_on_by_the_interval_from_the_run(self):
        schedule = Every(interval=40, next=40)
        assert [schedule.due(f) for f in (0, 39, 40, 55)] == [False, False, True, True]
        schedule.ran(55)  # counted from the frame count it ran at, not from the due date
        assert schedule.next == 95 and not schedule.due(94) and schedule.due(95)


class TestSchedules:
    def test_a_new_run_evaluates_at_once_and_logs_and_checkpoints_one_interval_in(self):
        config = RunConfig(
            eval=EvalSettings(every=50), logger=LoggerSettings(log_every=10), checkpoint=CheckpointSettings(every=200)
        )
        schedules = Schedules.from_config(config)
        assert (schedules.eval.interval, schedules.log.interval, schedules.checkpoint.interval) == (50, 10, 200)
        assert schedules.state_dict() == {"eval": 0, "log": 10, "checkpoint": 200}

    def test_load_keeps_the_objects_and_this_runs_intervals(self):
        schedules = Schedules.from_config(RunConfig(eval=EvalSettings(every=50)))
        evaluation = schedules.eval
        schedules.load_state_dict({"eval": 120, "log": 30, "checkpoint": 400})
        assert schedules.eval is evaluation  # the Evaluator holds it
        assert schedules.state_dict() == {"eval": 120, "log": 30, "checkpoint": 400}
        evaluation.ran(120)
        assert evaluation.next == 170


class TestRunCounters:
    def test_layout_is_the_checkpoint_counters_layout(self):
        state = _counters().state_dict()
        # The keys checkpoints have always held under "counters": changing them breaks resuming old runs.
        assert set(state) == {
            "frames",
            "agent_steps",
            "updates",
            "episodes",
            "learning",
            "next",
            "traj_offset",
            "stream",
            "env_faults",
            "guard",
        }
        assert state["next"] == {"eval": 0, "log": 5_000, "checkpoint": 50_000}
        assert state["guard"] == {"skipped": 0, "consecutive": 0}
        assert torch.equal(state["stream"]["steps"], torch.zeros(2, dtype=state["stream"]["steps"].dtype))

    def test_round_trip_restores_every_field(self):
        counters = _counters()
        counters.frames, counters.agent_steps, counters.updates, counters.episodes = 80, 40, 12, 3
        counters.env_faults, counters.learning = 1, True
        counters.schedules.log.ran(80)
        counters.guard.load_state_dict({"skipped": 2, "consecutive": 1})
        counters.stream.steps += 7
        resumed = _counters()
        stream, guard = resumed.stream, resumed.guard
        resumed.load_state_dict(counters.state_dict())
        assert (resumed.frames, resumed.agent_steps, resumed.updates, resumed.episodes) == (80, 40, 12, 3)
        assert (resumed.env_faults, resumed.learning) == (1, True)
        assert resumed.schedules.state_dict() == counters.schedules.state_dict()
        assert resumed.stream is stream and resumed.guard is guard  # restored in place
        assert guard.state_dict() == {"skipped": 2, "consecutive": 1}
        assert torch.equal(stream.steps, counters.stream.steps)

    @pytest.mark.parametrize("offset, end, saved", [(0, 0, 0), (0, 5, 5), (9, 9, 9), (9, 14, 14)])
    def test_the_saved_offset_is_one_past_the_last_episode_id(self, offset, end, saved):
        counters = _counters()
        counters.traj_offset, counters.episode_end = offset, end
        assert counters.state_dict()["traj_offset"] == saved
        resumed = _counters()
        resumed.load_state_dict(counters.state_dict())
        assert (resumed.traj_offset, resumed.episode_end) == (saved, saved)

    def test_loads_a_checkpoint_written_before_run_counters(self):
        # The "counters" entry as the Trainer wrote it field by field before RunCounters existed.
        written = {
            "frames": 120,
            "agent_steps": 60,
            "updates": 25,
            "episodes": 4,
            "learning": True,
            "next": {"eval": 160, "log": 140, "checkpoint": 160},
            "traj_offset": 6,
            "stream": FrameStream(2, "observation").state_dict(),
            "env_faults": 0,
            "guard": {"skipped": 1, "consecutive": 0},
        }
        counters = _counters()
        counters.load_state_dict(written)
        assert counters.state_dict().keys() == written.keys()
        assert {k: v for k, v in counters.state_dict().items() if k != "stream"} == {
            k: v for k, v in written.items() if k != "stream"
        }
