#!/usr/bin/env bash
# The main job: set up, then a short real training run on CPU (preset cpu_demo: pixel
# cartpole_swingup, tiny model; 8 minutes on 2 idle AVX2 cores of an AMD EPYC Zen 3, 14 on a
# Zen 1). Extra arguments are Hydra overrides, e.g. `bash scripts/demo.sh env.task=reacher_easy`.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/python.sh
bash scripts/setup.sh
export MUJOCO_GL="${MUJOCO_GL:-egl}"
export OMP_WAIT_POLICY="${OMP_WAIT_POLICY:-PASSIVE}"
exec "$PYTHON" examples/r2dreamer_dmc.py preset=cpu_demo "$@"
