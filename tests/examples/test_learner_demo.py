from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "examples" / "learner_demo.py"


def test_learner_demo_runs_and_reports():
    result = subprocess.run(
        [sys.executable, str(SCRIPT), "--updates", "3", "--batch", "2", "--length", "4"],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    summary = json.loads(result.stdout[result.stdout.index("{\n") :])
    assert summary["method"] == "r2dreamer" and summary["seconds_per_update_median"] > 0
    assert "loss_model_barlow" in summary["last_losses"]


def test_learner_demo_rejects_bad_arguments():
    result = subprocess.run(
        [sys.executable, str(SCRIPT), "--updates", "1"], capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 2 and "--updates must be >= 2" in result.stderr
