#!/usr/bin/env bash
# Build the sdist and the wheel, check them with twine, install the wheel into a fresh virtual
# environment outside the checkout (torch first, then the wheel, both from constraints.txt, no
# extras) and run scripts/smoke_installed.py there: the package imports from site-packages, the
# world-model loss runs on a TensorDict batch, and one make_agent update gives finite losses.
#
#   bash scripts/check_package.sh            # about 2 minutes; DIST=path keeps the built files there
#
# The wheel holds the library (torchrl_r2). The Hydra recipe (examples/r2dreamer_dmc.py and its
# configs under examples/configs), the scripts, tests and docs ship in the sdist and the repository.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT="$PWD"
BASE_PYTHON="${BASE_PYTHON:-python3}"
CONSTRAINTS="${CONSTRAINTS-$ROOT/constraints.txt}"
WORK="$(mktemp -d "${TMPDIR:-/tmp}/torchrl-r2-package.XXXXXX")"
trap 'rm -rf "$WORK"' EXIT
DIST="${DIST:-$WORK/dist}"
PIN=()
[ -n "$CONSTRAINTS" ] && PIN=(-c "$CONSTRAINTS")
# pip inside build's isolated environment reads PIP_CONSTRAINT: the build backend is pinned too.
[ -n "$CONSTRAINTS" ] && export PIP_CONSTRAINT="$CONSTRAINTS"

# 1. The tools (the release extra of pyproject.toml) in an environment of their own.
"$BASE_PYTHON" -m venv "$WORK/tools"
mapfile -t TOOLS < <("$WORK/tools/bin/python" -c 'import tomllib
print("\n".join(tomllib.load(open("pyproject.toml", "rb"))["project"]["optional-dependencies"]["release"]))')
"$WORK/tools/bin/python" -m pip install -q --disable-pip-version-check "${PIN[@]}" "${TOOLS[@]}"

# 2. The sdist, then the wheel built from it (so the wheel cannot hold what the sdist lacks).
rm -rf "$DIST"
"$WORK/tools/bin/python" -m build --outdir "$DIST" "$ROOT" > "$WORK/build.log" 2>&1 \
  || { cat "$WORK/build.log" >&2; exit 1; }
"$WORK/tools/bin/python" -m twine check --strict "$DIST"/*
unset PIP_CONSTRAINT

# 3. A user's environment: torch first (a bare torch may pull a CUDA build), then the wheel.
"$BASE_PYTHON" -m venv "$WORK/user"
PIP=("$WORK/user/bin/python" -m pip install -q --disable-pip-version-check "${PIN[@]}")
if [ "${TORCH_CPU:-0}" = "1" ]; then
  "${PIP[@]}" --index-url https://download.pytorch.org/whl/cpu "torch==2.13.0"
else
  "${PIP[@]}" "torch==2.13.0"
fi
"${PIP[@]}" "$DIST"/*.whl

# 4. The smoke test, run from outside the checkout so that only the installed package can import.
cd "$WORK"
OMP_NUM_THREADS=1 "$WORK/user/bin/python" "$ROOT/scripts/smoke_installed.py"
echo "check_package: $(cd "$DIST" && ls | tr '\n' ' ')built, twine-checked and installed into a fresh venv"
