"""benchmarks/random_baseline.py: one random-policy episode per seeded env, on any suite."""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import random_baseline  # noqa: E402


def test_crafter_rates_and_score_follow_the_episodes():
    pytest.importorskip("crafter")
    from torchrl_r2.envs.crafter import CRAFTER_ACHIEVEMENTS, crafter_score

    result = random_baseline.measure("crafter_reward", episodes=2, seed=3)
    json.dumps(result)
    assert (result["suite"], result["seeds"], len(result["lengths"])) == ("crafter", [3, 4], 2)
    for name in CRAFTER_ACHIEVEMENTS:
        unlocked = result[f"unlocked_{name}"]
        assert len(unlocked) == 2
        assert result[f"achievement_{name}_rate"] == sum(unlocked) / 2
    rates = [100 * result[f"achievement_{name}_rate"] for name in CRAFTER_ACHIEVEMENTS]
    assert result["crafter_score"] == pytest.approx(crafter_score(rates))
    assert math.isfinite(result["return_mean"]) and result["terminated"] <= 2
    # seeded: the same episodes again
    again = random_baseline.measure("crafter_reward", episodes=2, seed=3)
    assert again["returns"] == result["returns"] and again["lengths"] == result["lengths"]


def test_atari_episodes_end_at_game_over_and_repeat():
    pytest.importorskip("ale_py")
    first, again = (random_baseline.measure("atari_breakout", episodes=2, seed=0) for _ in range(2))
    assert first["suite"] == "atari" and first["terminated"] == 2  # game over is a terminal state
    assert first["returns"] == again["returns"] and first["lengths"] == again["lengths"]
    assert not any(key.endswith("_rate") for key in first)  # no extras on Atari
