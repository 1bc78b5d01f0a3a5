#!/usr/bin/env bash
# Install everything torchrl-r2 needs on a fresh machine (idempotent, quick when done).
# torch first and pinned: an open range would pull a multi-GB CUDA build.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python3}"
# metaworld 3.1.1 pins mujoco==3.3.0, the version the dmc extra pins too (env-matrix.md).
# cluster (ray, submitit and their Hydra launchers, about 1 minute and 300 MB) and analysis (rliable)
# are there for the sweep tests (tests/analysis/test_sweeps.py).
EXTRAS="${EXTRAS:-dmc,metaworld,atari,crafter,memorymaze,dev,wandb,tensorboard,cluster,analysis}"

"$PYTHON" -m pip install -q --disable-pip-version-check "torch==2.13.0"
"$PYTHON" -m pip install -q --disable-pip-version-check -e ".[${EXTRAS}]"

# Headless MuJoCo rendering (MUJOCO_GL=egl on Mesa): install the EGL packages when missing.
if ! dpkg -s libegl1 libopengl0 libgl1-mesa-dri >/dev/null 2>&1; then
  if [ "$(id -u)" = "0" ]; then
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
      libegl1 libopengl0 libgl1-mesa-dri >/dev/null
  else
    echo "warning: libegl1 libopengl0 libgl1-mesa-dri are missing and we are not root;" \
      "pixel rendering (MUJOCO_GL=egl), the demo and the pixel tests will fail until they are installed" >&2
  fi
fi

# A C++ compiler for TorchInductor on CPU (train.compile=regional, the cpu_demo's setting).
if ! command -v "${CXX:-g++}" >/dev/null 2>&1; then
  if [ "$(id -u)" = "0" ]; then
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends g++ >/dev/null
  else
    echo "warning: no C++ compiler (${CXX:-g++}); train.compile=regional needs one, use train.compile=off" >&2
  fi
fi
