#!/usr/bin/env bash
# Install everything torchrl-r2 needs on a fresh machine (idempotent, quick when done), into the
# Python of scripts/python.sh: $PYTHON, else the active virtual environment, else the checkout's .venv.
#
# Versions: every package is installed at the version of constraints.txt, the set the test suite and
# CI passed with (pip's -c: a constraint pins a package without asking for it). pyproject.toml keeps
# open ranges for installing the library into an environment of your own. CONSTRAINTS= (empty)
# installs the newest versions those ranges allow; scripts/refresh_pins.sh does that in a new
# environment, runs the tests and rewrites the pins.
#
# torch first, pinned: pip then keeps that build. On most Linux machines PyPI's torch==2.13.0 is the
# CUDA build (several GB with its CUDA libraries); TORCH_CPU=1 takes the CPU-only wheel from
# PyTorch's CPU index instead (about 200 MB).
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/python.sh
# metaworld 3.1.1 pins mujoco==3.3.0 (newer MuJoCo breaks Meta-World), the version the dmc extra pins too.
# cluster (ray, submitit and their Hydra launchers, about 1 minute and 300 MB) and analysis (rliable)
# are there for the sweep tests (tests/analysis/test_sweeps.py).
EXTRAS="${EXTRAS:-dmc,metaworld,atari,crafter,memorymaze,dev,wandb,tensorboard,cluster,analysis}"
CONSTRAINTS="${CONSTRAINTS-constraints.txt}"
PIP=("$PYTHON" -m pip install -q --disable-pip-version-check)
[ -n "$CONSTRAINTS" ] && PIP+=(-c "$CONSTRAINTS")

if [ "${TORCH_CPU:-0}" = "1" ]; then
  "${PIP[@]}" --index-url https://download.pytorch.org/whl/cpu "torch==2.13.0"
else
  "${PIP[@]}" "torch==2.13.0"
fi
"${PIP[@]}" -e ".[${EXTRAS}]"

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
