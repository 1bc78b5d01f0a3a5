#!/usr/bin/env bash
# The main job: set up, then run the CPU demo (see README.md). Arguments go to the script.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export MUJOCO_GL="${MUJOCO_GL:-egl}"
exec "${PYTHON:-python3}" examples/learner_demo.py "$@"
