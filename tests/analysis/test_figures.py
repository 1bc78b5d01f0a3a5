from __future__ import annotations

import json
import logging

import numpy as np
import pytest
from matplotlib.image import imread

from torchrl_r2.analysis.figures import (
    RunCurve,
    aggregate_curves,
    common_grid,
    main,
    read_run_curve,
    task_curves,
)
from torchrl_r2.analysis.runs import find_run_dirs, read_eval_history

# method -> task -> seed -> (eval frames, eval returns); frames differ between runs on purpose.
RUNS = {
    "r2dreamer": {
        "task_a": {0: ([0, 100, 200], [0, 10, 20]), 1: ([0, 50, 150, 250], [0, 10, 30, 50])},
        "task_b": {0: ([0, 200], [100, 300]), 1: ([0, 100, 200], [0, 0, 100])},
        "task_c": {0: ([0, 200], [5, 5]), 1: ([0, 100, 200], [1, 2, 3])},
    },
    "dreamer": {
        "task_a": {0: ([0, 400], [0, 40]), 1: ([0, 400], [0, 80])},
    },
}
# On the grid [0, 100, 200] (r2dreamer: every run reaches 200 frames), by hand:
# seed 0: task_a 0 10 20, task_b 100 200 300, task_c 5 5 5 -> mean 35 71.67 108.33, median 5 10 20
# seed 1: task_a 0 20 40, task_b   0   0 100, task_c 1 2 3 -> mean 0.33 7.33 47.67, median 0 2 40
AGGREGATE_MEAN = [17.0 + 2 / 3, 39.5, 78.0]
AGGREGATE_MEAN_STD = [17.0 + 1 / 3, 32.0 + 1 / 6, 30.0 + 1 / 3]
AGGREGATE_MEDIAN = [2.5, 6.0, 30.0]
AGGREGATE_MEDIAN_STD = [2.5, 4.0, 10.0]


def _write_run(root, method, task, seed, frames, returns, **model):
    run = root / method / task / f"seed{seed}"
    run.mkdir(parents=True)
    config = {
        "model": {"rep_loss": method, "size": "tiny", **model},
        "train": {"task": task, "seed": seed},
    }
    (run / "config.json").write_text(json.dumps(config))
    lines = [{"frames": f, "returns": [r], "return_mean": float(r)} for f, r in zip(frames, returns)]
    (run / "eval.jsonl").write_text("".join(json.dumps(line) + "\n" for line in lines))
    return run


@pytest.fixture
def runs_root(tmp_path):
    root = tmp_path / "runs"
    for method, tasks in RUNS.items():
        for task, seeds in tasks.items():
            for seed, (frames, returns) in seeds.items():
                _write_run(root, method, task, seed, frames, returns)
    return root


def _curves(root):
    return [read_run_curve(run) for run in find_run_dirs([root])]


class TestAggregation:
    def test_task_curves_mean_and_std_over_seeds(self, runs_root):
        bands = task_curves(_curves(runs_root), points=3)
        band = bands[("r2dreamer", "task_a")]
        np.testing.assert_allclose(band.frames, [0, 100, 200])
        np.testing.assert_allclose(band.mean, [0, 15, 30])
        np.testing.assert_allclose(band.std, [0, 5, 10])
        assert band.seeds == [0, 1]
        # dreamer's runs reach 400 frames: its own grid
        np.testing.assert_allclose(bands[("dreamer", "task_a")].frames, [0, 200, 400])
        np.testing.assert_allclose(bands[("dreamer", "task_a")].mean, [0, 30, 60])

    def test_aggregate_mean_and_median_over_tasks_std_over_seeds(self, runs_root):
        result = aggregate_curves(_curves(runs_root), points=3)["r2dreamer"]
        assert result["tasks"] == ["task_a", "task_b", "task_c"]
        np.testing.assert_allclose(result["mean"].frames, [0, 100, 200])
        np.testing.assert_allclose(result["mean"].mean, AGGREGATE_MEAN)
        np.testing.assert_allclose(result["mean"].std, AGGREGATE_MEAN_STD)
        np.testing.assert_allclose(result["median"].mean, AGGREGATE_MEDIAN)
        np.testing.assert_allclose(result["median"].std, AGGREGATE_MEDIAN_STD)

    def test_seed_missing_on_a_task_is_left_out(self, runs_root, caplog):
        _write_run(runs_root, "r2dreamer", "task_a", 2, [0, 200], [7, 7])
        with caplog.at_level(logging.WARNING):
            result = aggregate_curves(_curves(runs_root), points=3)["r2dreamer"]
        assert result["mean"].seeds == [0, 1] and "seeds [2]" in caplog.text
        np.testing.assert_allclose(result["mean"].mean, AGGREGATE_MEAN)
        # ... but the task curve uses it
        assert task_curves(_curves(runs_root), points=3)[("r2dreamer", "task_a")].seeds == [0, 1, 2]

    def test_no_common_seed(self):
        curves = [RunCurve("m", task, seed, np.array([0.0, 1.0]), np.zeros(2)) for task, seed in [("a", 0), ("b", 1)]]
        with pytest.raises(ValueError, match="method 'm': no seed ran on every task"):
            aggregate_curves(curves)

    def test_duplicate_run_is_an_error(self, runs_root, tmp_path):
        _write_run(tmp_path / "copy", "r2dreamer", "task_a", 0, [0, 10], [0, 1])
        with pytest.raises(ValueError, match="two runs for method 'r2dreamer', task 'task_a', seed 0"):
            task_curves(_curves(runs_root) + _curves(tmp_path / "copy"))

    def test_grid_never_extrapolates(self):
        a = RunCurve("m", "t", 0, np.array([0.0, 30.0, 90.0]), np.zeros(3))
        b = RunCurve("m", "t", 1, np.array([10.0, 50.0]), np.zeros(2))
        np.testing.assert_allclose(common_grid([a, b], points=5), [10, 20, 30, 40, 50])
        c = RunCurve("m", "t", 2, np.array([60.0, 70.0]), np.zeros(2))
        with pytest.raises(ValueError, match="share no frame range"):
            common_grid([b, c])


class TestReading:
    def test_resumed_run_keeps_the_last_line_per_frame(self, tmp_path):
        run = _write_run(tmp_path, "r2dreamer", "t", 0, [0, 100, 100, 200], [1, 2, 3, 4])
        assert [(e["frames"], e["return_mean"]) for e in read_eval_history(run)] == [
            (0, 1),
            (100, 3),
            (200, 4),
        ]

    def test_method_keys_labels_and_metric(self, tmp_path):
        run = _write_run(tmp_path, "r2dreamer", "t", 4, [0, 10], [1, 2], barlow_twins={"lambda_barlow": 0.1})
        curve = read_run_curve(run, method_keys=("model.method.name", "model.method.lambda_barlow"))
        assert (curve.method, curve.task, curve.seed) == ("r2dreamer/0.1", "t", 4)
        # A run saved with the flat names of older versions answers today's.
        old = _write_run(tmp_path / "old", "r2dreamer", "t", 4, [0, 10], [1, 2], lambda_barlow=0.2)
        assert read_run_curve(old, method_keys=("model.method.lambda_barlow",)).method == "0.2"
        assert read_run_curve(run, labels={"r2dreamer": "R2-Dreamer"}).method == "R2-Dreamer"
        with pytest.raises(KeyError, match="no 'success' at frames"):
            read_run_curve(run, metric="success")
        with pytest.raises(KeyError, match="no 'model.encoder'"):
            read_run_curve(run, method_keys=("model.encoder",))

    def test_no_runs_found(self, tmp_path):
        with pytest.raises(FileNotFoundError, match="no run directory"):
            find_run_dirs([tmp_path])


class TestCommand:
    def test_writes_figures_and_numbers(self, runs_root, tmp_path):
        out = tmp_path / "figures"
        summary = main([str(runs_root), "--out", str(out), "--points", "3", "--label", "dreamer=DreamerV3"])
        for name in ("tasks.png", "aggregate.png"):
            image = imread(out / name)
            assert image.ndim == 3 and image.shape[0] > 100 and image.std() > 0
        saved = json.loads((out / "curves.json").read_text())
        assert saved == summary
        assert sorted(saved["aggregate"]) == ["DreamerV3", "r2dreamer"]
        np.testing.assert_allclose(saved["aggregate"]["r2dreamer"]["median"]["mean"], AGGREGATE_MEDIAN)
        np.testing.assert_allclose(saved["tasks"]["task_a"]["r2dreamer"]["std"], [0, 5, 10])
        assert sorted(saved["tasks"]["task_a"]) == ["DreamerV3", "r2dreamer"] and len(saved["runs"]) == 8
