#!/usr/bin/env bash
# Set up (see setup.sh) and run the default test suite: unit tests and doctests.
# Extra arguments go to pytest, e.g. `bash scripts/test.sh -m slow` for the slow tests.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export MUJOCO_GL="${MUJOCO_GL:-egl}"
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
if [ "$#" -eq 0 ]; then set -- -m "not slow"; fi
exec "${PYTHON:-python3}" -m pytest "$@"
