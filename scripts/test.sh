#!/usr/bin/env bash
# Set up (see setup.sh) and run the default test suite: unit tests and doctests, on
# TEST_WORKERS processes (pytest-xdist; default 2, one per core of the project's machines;
# 0 runs in this process). Extra arguments go to pytest instead of the default
# `-m "not slow"`, e.g. `bash scripts/test.sh -m slow` for the slow tests, or
# `bash scripts/test.sh -m "not slow" --random-order` for a shuffled order.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/python.sh
bash scripts/setup.sh
export MUJOCO_GL="${MUJOCO_GL:-egl}"
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
if [ "$#" -eq 0 ]; then set -- -m "not slow"; fi
WORKERS="${TEST_WORKERS:-2}"
if [ "$WORKERS" != "0" ]; then set -- -n "$WORKERS" --dist loadgroup "$@"; fi
exec "$PYTHON" -m pytest "$@"
