"""Every combination of the run's independent switches runs to its summary, or fails fast: none hangs.

The switches (docs/robustness.md, the table of what a run survives): ``train.collection`` (sync, async)
x ``env.backend`` (serial, parallel) x ``train.compile`` (off, regional) x ``train.mixed_precision`` (false, true) x
``eval.background`` (false, true). The six runs below cover every pair of values of any two switches
(a pairwise covering array: 6 runs instead of 32), each a short pixel run of the tiny model with
TorchRL's stride-2 encoder (the cpu_demo's, whose fused norms are compiled cells under
``regional``). Each run is its own process started with TorchRL's default start method (spawn),
as a user's would be, under a time limit: a run that hangs, in training or at exit, fails here
instead of stalling CI. Regional compilation uses Dynamo's ``eager`` backend here (the same
compiled cells, without Inductor's code generation, which takes minutes on a cold cache).
Values are explicit (no ``auto``), one run per row.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
pytest.importorskip("dm_control")

#: (collection, env_backend, compile, mixed_precision, eval_background): each switch on alone, then all of them
#: together, which covers every pair of values of two switches with the fewest worker processes started.
ROWS = [
    ("sync", "serial", "off", False, True),
    ("sync", "serial", "off", True, False),
    ("sync", "serial", "regional", False, False),
    ("sync", "parallel", "off", False, False),
    ("async", "serial", "off", False, False),
    ("async", "parallel", "regional", True, True),
]
SWITCHES = ("train.collection", "env.backend", "train.compile", "train.mixed_precision", "eval.background")

_RUN = """
import json, sys
import torch
import torchrl  # before dm_control
from torchrl_r2 import R2DreamerConfig
from torchrl_r2.training import RunConfig, Trainer

if __name__ == "__main__":  # spawned workers import this file
    # The cells are compiled objects as with Inductor (which cannot leave this process) but Dynamo's graphs run
    # eagerly: Inductor's code generation takes minutes on a cold cache here (tests/test_regional_compile.py checks it).
    compile_with_inductor = torch.compile
    torch.compile = lambda function, **options: compile_with_inductor(function, **{"backend": "eager", **options})
    switches, run_dir = json.loads(sys.argv[1]), sys.argv[2]
    model = R2DreamerConfig(size="tiny", encoder="torchrl", imagination_horizon=2, warmup_updates=0)
    train = RunConfig.from_overrides({
        "env.task": "cartpole_balance", "env.image_size": 32, "env.time_limit": 10, "env.num_envs": 1,
        "train.steps": 20, "train.steps_per_collect": 5, "train.batch_size": 2, "train.batch_length": 4,
        "train.train_ratio": 4, "train.replay_capacity": 200, "eval.every": 10**6, "eval.episodes": 1,
        "eval.final_episodes": 1, "eval.video_every": 0, "logger.log_every": 10**6, "checkpoint.every": 10**6,
        "logger.backend": "none", "threads": 1, "progress": False, "run_dir": run_dir, **switches,
    })
    summary = Trainer(model, train).run()
    print("SUMMARY", json.dumps({"frames": summary["frames"], "updates": summary["updates"]}))
"""


def _pairs(rows) -> set:
    return {(i, j, row[i], row[j]) for row in rows for i in range(len(row)) for j in range(i + 1, len(row))}


def test_the_rows_cover_every_pair_of_values():
    assert set(FAST_ROWS) <= set(ROWS)
    assert all({row[i] for row in FAST_ROWS} == {row[i] for row in ROWS} for i in (0, 1, 2, 4))
    values = [sorted({row[i] for row in ROWS}, key=str) for i in range(len(SWITCHES))]
    assert all(len(v) == 2 for v in values)
    every = {
        (i, j, a, b)
        for i in range(len(values))
        for j in range(i + 1, len(values))
        for a in values[i]
        for b in values[j]
    }
    assert _pairs(ROWS) == every


#: The rows of the default suite: one with every switch on and a cheap one with the others' values;
#: the other four complete the pairs under ``-m slow``.
FAST_ROWS = [("sync", "serial", "off", True, False), ("async", "parallel", "regional", True, True)]


@pytest.mark.timeout(300)
@pytest.mark.parametrize(
    "row",
    [pytest.param(row, marks=() if row in FAST_ROWS else pytest.mark.slow) for row in ROWS],
    ids=["-".join(str(v) for v in row) for row in ROWS],
)
def test_a_combination_runs_to_its_summary(row, tmp_path):
    switches = dict(zip(SWITCHES, row))
    script = tmp_path / "run.py"
    script.write_text(textwrap.dedent(_RUN))
    start = time.monotonic()
    try:
        done = subprocess.run(
            [sys.executable, str(script), json.dumps(switches), str(tmp_path / "run")],
            capture_output=True,
            text=True,
            timeout=240,
            env={**os.environ, "OMP_NUM_THREADS": "1"},
        )
    except subprocess.TimeoutExpired as error:
        pytest.fail(f"{switches}: no summary after {error.timeout} s (a hang); output:\n{(error.stderr or '')[-3000:]}")
    assert done.returncode == 0, f"{switches} failed:\n{done.stderr[-4000:]}"
    (line,) = [line for line in done.stdout.splitlines() if line.startswith("SUMMARY ")]
    summary = json.loads(line.removeprefix("SUMMARY "))
    assert summary["frames"] >= 20 and summary["updates"] > 0, summary
    assert (tmp_path / "run" / "summary.json").is_file()
    print(f"{switches}: {time.monotonic() - start:.1f} s")
