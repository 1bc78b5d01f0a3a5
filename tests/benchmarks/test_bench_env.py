from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
pytest.importorskip("dm_control")
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import bench_env  # noqa: E402


class TestMeasure:
    @pytest.mark.parametrize("task", ["reacher_subtle", pytest.param("cartpole_balance", marks=pytest.mark.slow)])
    def test_json_structure(self, task):
        result = bench_env.measure(task, steps=2, rounds=2, image_size=16)
        json.dumps(result)
        assert result["task"] == task and result["camera_id"] == 0
        assert len(result["rounds"]) == 2
        for speeds in result["rounds"]:
            assert speeds["torchrl_r2"] > 0 and speeds["raw"] > 0
            assert speeds["ratio"] == pytest.approx(speeds["torchrl_r2"] / speeds["raw"])
        assert result["ratio"] == pytest.approx(result["torchrl_r2"] / result["raw"])
        assert "parallel" not in result

    def test_atari_loop_matches_and_is_timed(self):
        pytest.importorskip("ale_py")
        result = bench_env.measure("atari_pong", steps=20, rounds=2)
        json.dumps(result)
        assert result["benchmark"] == "atari_pixel_env_throughput" and result["action_repeat"] == 4
        assert result["frame_max_abs_diff"] == {"atari_pong": 0}  # the raw loop gives our frames exactly
        for speeds in result["rounds"]:
            assert speeds["torchrl_r2_fixed_actions"] > 0 and speeds["torchrl_r2_base_env_step"] > 0
        assert {"ratio_fixed_actions", "ratio_base_env_step"} <= set(result)

    @pytest.mark.slow  # the same measurement as the other suites' loops, on the slowest env to build
    def test_memory_maze_loop(self):
        pytest.importorskip("memory_maze")
        result = bench_env.measure("memory_maze_9x9", steps=2, rounds=1, image_size=16)
        json.dumps(result)
        assert result["benchmark"] == "memorymaze_pixel_env_throughput" and result["action_repeat"] == 1
        assert result["frame_max_abs_diff"] == {"memory_maze_9x9": 0}
        assert result["rounds"][0]["torchrl_r2"] > 0 and result["rounds"][0]["raw"] > 0
