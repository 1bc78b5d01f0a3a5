"""benchmarks/bench_env.py --task crafter_reward: its JSON."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
pytest.importorskip("dm_control")
pytest.importorskip("crafter")
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import bench_env  # noqa: E402


def test_bench_env_crafter_structure():
    result = bench_env.measure_crafter("crafter_reward", steps=5, rounds=2, image_size=32)
    json.dumps(result)
    assert result["task"] == "crafter_reward" and result["action_repeat"] == 1 and len(result["rounds"]) == 2
    for speeds in result["rounds"]:
        ours, raw = speeds["torchrl_r2"], speeds["raw"]
        assert speeds["ratio"] == pytest.approx(ours["steps_per_s"] / raw["steps_per_s"])
        assert ours["resets"] == raw["resets"] == 1  # the first reset; no episode ends within 5 steps
        assert ours["steps_per_s_with_resets"] < ours["steps_per_s"]
