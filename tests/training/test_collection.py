"""The training collector: env.backend and train.collection, and a run that survives a dead worker process.

A real worker process is SIGKILLed by its pid in the middle of a run: a
``ParallelEnv`` worker (``sync``), or the ``AsyncCollector``'s own process
(``async``). The run must finish, count the fault, end the episodes the dead envs
held as truncated, and store every collected transition exactly once: the replay
rows are compared, in storage order, with a journal of the batches the frame stream
was given (the audit of ``test_kill.py``).
"""

from __future__ import annotations

import collections
import json
import multiprocessing
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest
import torch

os.environ.setdefault("MUJOCO_GL", "egl")
import torchrl  # noqa: E402,F401  (torchrl before dm_control)

pytest.importorskip("dm_control")

from run_configs import state_loop_config  # noqa: E402
from test_kill import _replayed_transitions, _row_prints, _transition_prints  # noqa: E402
from torchrl_r2 import R2DreamerConfig, make_agent  # noqa: E402
from torchrl_r2.training import RunConfig, RunEnvSettings, TrainSettings  # noqa: E402
from torchrl_r2.training import trainer as trainer_module  # noqa: E402
from torchrl_r2.training.collection import (  # noqa: E402
    TrainingCollection,
    WorkerFaultError,
    WorkerStartError,
    make_batched_env,
)
from torchrl_r2.training.frames import TRAJ_KEY  # noqa: E402
from torchrl_r2.training.replay import stored_rows  # noqa: E402

N = 2


def _configs(run_dir, **fields):
    model = R2DreamerConfig(size="tiny", imagination_horizon=2, warmup_updates=0)
    train = state_loop_config(
        run_dir,
        time_limit=60,
        frames=160,
        num_envs=N,
        batch_length=8,
        replay_capacity=2000,
        final_episodes=1,
        log_every=40,
        logger="none",
        **fields,
    )
    return model, train


class _Journal:
    """Wraps the Trainer's frame stream: records each batch's transitions and rows; kills a worker at batch ``at``."""

    def __init__(self, trainer, at: int | None):
        self.trainer, self.stream, self.at = trainer, trainer.counters.stream, at
        self.rows, self.transitions, self.batches, self.killed = [], [], [], None

    def __getattr__(self, name):
        return getattr(self.stream, name)

    def __call__(self, data):
        rows = self.stream(data)
        self.batches.append(rows)
        self.rows += _row_prints(rows)
        self.transitions += _transition_prints(
            torch.arange(N).unsqueeze(1).expand(N, data.shape[1]),
            data.get("action"),
            data.get(("next", "reward")),
            data.get(TRAJ_KEY),
        )
        if len(self.batches) == self.at:
            victim = self.trainer.collection.processes()[-1]
            self.killed = victim.pid
            os.kill(victim.pid, signal.SIGKILL)
            victim.join(10)  # dead, and seen dead, before the learner goes on
        return rows


def _child(run_dir: str, report: str, start_method: str, kill_at: int | None, fields: dict) -> None:
    """Run the Trainer with worker processes started by ``start_method``; write what the parent checks."""
    torch.set_num_threads(1)
    multiprocessing.set_start_method(start_method, force=True)  # torchrl follows a start method set globally
    trainer = trainer_module.Trainer(*_configs(run_dir, **fields))
    journal = _Journal(trainer, kill_at)
    trainer.counters.stream = journal
    summary = trainer.run()
    stored = stored_rows(trainer.buffer)
    want = collections.Counter(journal.transitions)
    held = collections.Counter(_replayed_transitions(stored, journal.stream.pending))
    result = {
        "killed": journal.killed,
        "frames": summary["frames"],
        "agent_steps": trainer.counters.agent_steps,
        "updates": trainer.updates,
        "updates_per_step": trainer.config.train.updates_per_step,
        "env_faults": trainer.env_faults,
        "rows_in_order": _row_prints(stored) == journal.rows,
        "transitions": sum(want.values()),
        "lost": sum((want - held).values()),
        "duplicated": sum((held - want).values()),
        # each stream's steps run 0, 1, 2, ... with no gap or repeat
        "steps_contiguous": all(
            torch.equal(steps, torch.arange(steps.numel()))
            for steps in (stored.get("step")[stored.get("stream") == env] for env in range(N))
        ),
    }
    if kill_at is not None:
        # The batch after the rebuild first ends each env's open episode: a truncated, not terminated, last frame.
        after = journal.batches[kill_at]
        heads = [after[after.get("stream") == env][0] for env in range(N)]
        result["cut"] = [bool(row.get("truncated").item() and row.get("done").item()) for row in heads]
        result["cut_terminated"] = [bool(row.get("terminated").item()) for row in heads]
    Path(report).write_text(json.dumps(result))


def _run(tmp_path, start_method: str, kill_at: int | None, **fields) -> dict:
    report = tmp_path / "report.json"
    process = multiprocessing.get_context("fork").Process(
        target=_child, args=(str(tmp_path / "run"), str(report), start_method, kill_at, fields)
    )
    process.start()
    process.join(300)
    if process.is_alive():
        process.kill()
    assert process.exitcode == 0, f"the training child failed (exit code {process.exitcode})"
    result = json.loads(report.read_text())
    assert result["frames"] >= 160 and result["transitions"] >= result["agent_steps"] > 0
    assert result["rows_in_order"] and result["steps_contiguous"]
    assert result["lost"] == 0 and result["duplicated"] == 0, result
    return result


def _check_recovered(result: dict) -> None:
    assert result["killed"] is not None and result["env_faults"] == 1
    assert result["cut"] == [True] * N and result["cut_terminated"] == [False] * N


# Fork starts the workers in a fraction of a second; spawn (torchrl's default) re-imports torch and dm_control.
START_METHODS = ["fork", pytest.param("spawn", marks=pytest.mark.slow)]


class TestDeadWorker:
    @pytest.mark.parametrize("start_method", START_METHODS)
    def test_a_killed_parallel_env_worker_rebuilds_the_env_and_the_run_goes_on(self, tmp_path, start_method):
        _check_recovered(_run(tmp_path, start_method, kill_at=2, env_backend="parallel"))

    @pytest.mark.parametrize("start_method", START_METHODS)
    def test_a_killed_async_collector_process_is_rebuilt(self, tmp_path, start_method):
        _check_recovered(_run(tmp_path, start_method, kill_at=2, collection="async", weight_sync_every=1))


class TestAsyncCollection:
    @pytest.mark.parametrize("backend", ["serial", "parallel"])  # parallel: env workers inside the collector's
    @pytest.mark.parametrize("start_method", START_METHODS)
    def test_async_collection_stores_every_transition_once_and_keeps_the_ratio(self, tmp_path, start_method, backend):
        result = _run(
            tmp_path, start_method, kill_at=None, collection="async", weight_sync_every=2, env_backend=backend
        )
        assert result["env_faults"] == 0
        # The learner trained what the ratio allows for the frames it stored (from the first full slice on).
        expected = result["updates_per_step"] * result["agent_steps"]
        assert expected / 2 <= result["updates"] <= expected + 1


class TestOptions:
    @pytest.mark.parametrize(("path", "value"), [("env.backend", "threads"), ("train.collection", "background")])
    def test_unknown_values_name_the_option(self, path, value):
        with pytest.raises(ValueError, match=path):
            RunConfig.from_overrides({"env.task": "cartpole_balance", path: value})

    def test_weight_sync_every_must_be_positive(self):
        with pytest.raises(ValueError, match="weight_sync_every"):
            RunConfig(env=RunEnvSettings(task="cartpole_balance"), train=TrainSettings(weight_sync_every=0))

    def test_make_batched_env_backends(self):
        model, train = _configs("unused")
        env = make_batched_env(model, train, 2, seed=0, backend="parallel")
        try:
            assert type(env).__name__ == "ParallelEnv" and env.batch_size == (2,)
        finally:
            env.close(raise_if_closed=False)  # never started: ParallelEnv starts its workers lazily
        with pytest.raises(ValueError, match="env.backend"):
            make_batched_env(model, train, 2, seed=0, backend="threads")

    def test_restarts_in_a_row_end_the_run(self, monkeypatch):
        # Every collector built has a worker process that is already dead: after max_restarts rebuilds in a row
        # the run ends with the failure chained, instead of rebuilding forever.
        dead = torch.multiprocessing.get_context("spawn").Process(target=os.getpid)
        dead.start()
        dead.join()
        built = []

        class Broken:
            env = type("Env", (), {"_workers": [dead]})()

            def __iter__(self):
                raise RuntimeError("Cannot proceed, worker 0 dead.")

            def shutdown(self, **kwargs):
                pass

        def build(collection):
            built.append(collection.restarts)
            return Broken()

        monkeypatch.setattr(TrainingCollection, "_build", build)
        model, train = _configs("unused")
        collection = TrainingCollection(model, train, None, lambda: 0, max_restarts=2)
        assert collection.dead_processes() == [f"pid {dead.pid} (exit code 0)"]
        with pytest.raises(WorkerFaultError, match="max_restarts=2") as error:
            next(iter(collection))
        assert built == [0, 1, 2] and isinstance(error.value.__cause__, RuntimeError)


# A training process whose async collector fails while its worker starts: the env factory raises in the worker.
_FAILING_START = """
import multiprocessing, sys
multiprocessing.set_start_method("fork", force=True)  # the worker starts in a fraction of a second
import torchrl  # before dm_control
from torchrl_r2 import R2DreamerConfig, make_agent
from torchrl_r2.training import RunEnvSettings, RunConfig, TrainSettings
from torchrl_r2.training import collection


def failing_env(*args):
    raise RuntimeError("the env failed in the worker: marker-42")


collection.make_batched_env = failing_env  # pickled by reference: the forked worker has it
model = R2DreamerConfig(size="tiny")
train = RunConfig(
    env=RunEnvSettings(task="cartpole_balance", from_pixels=False, num_envs=1), train=TrainSettings(collection="async")
)
agent = make_agent(model, observation_shape=(5,), action_dim=1)
collection.TrainingCollection(model, train, agent.policy, lambda: 0)
"""


class TestStartFailures:
    @pytest.mark.timeout(120)
    def test_a_worker_failing_at_start_raises_its_own_traceback_and_the_process_exits(self, tmp_path):
        # TorchRL 0.14 left the process hanging at exit after such a failure (its weight sync's queues).
        script = tmp_path / "failing_start.py"
        script.write_text(textwrap.dedent(_FAILING_START))
        start = time.monotonic()
        done = subprocess.run(
            [sys.executable, str(script)],
            capture_output=True,
            text=True,
            timeout=100,
            env={**os.environ, "OMP_NUM_THREADS": "1"},
        )
        assert done.returncode != 0
        assert "Worker traceback" in done.stderr and "marker-42" in done.stderr, done.stderr[-3000:]
        assert "in failing_env" in done.stderr  # the worker's own frame
        assert time.monotonic() - start < 100

    def test_a_policy_that_cannot_travel_is_named_before_any_process_starts(self):
        model, train = _configs("unused", collection="async")
        agent = make_agent(model, observation_shape=(5,), action_dim=1)
        agent.policy.lock = threading.Lock()
        before = multiprocessing.active_children()
        with pytest.raises(
            WorkerStartError,
            match=r"collector's policy \(TensorDictSequential\) cannot be sent .*"
            r"cannot pickle '_thread.lock' object",
        ):
            TrainingCollection(model, train, agent.policy, lambda: 0)
        assert multiprocessing.active_children() == before
