#!/usr/bin/env bash
# Refresh constraints.txt: install the newest versions that pyproject.toml's ranges allow into a new
# virtual environment (outside the checkout), run the default test suite and the documentation build
# with them, and only if both pass, write them as the new pins. An upgrade is then a commit that
# CI checks like any other. Extra arguments go to pytest (default: the default suite).
#
#   bash scripts/refresh_pins.sh          # about the time of the test suite plus two installs
#   git diff constraints.txt              # what changed
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT="$PWD"
WORK="$(mktemp -d "${TMPDIR:-/tmp}/torchrl-r2-pins.XXXXXX")"
trap 'rm -rf "$WORK"' EXIT
"${PYTHON:-python3}" -m venv "$WORK/venv"
export PYTHON="$WORK/venv/bin/python"

# 1. The newest allowed versions, nothing pinned (torch stays at the version setup.sh asks for).
CONSTRAINTS= bash scripts/setup.sh
# The docs venv is built from the same Python by docs.sh; start it afresh, unpinned too.
rm -rf build/docs-venv
CONSTRAINTS= bash scripts/docs.sh >/dev/null

# 2. The candidate pins: the main environment, then the docs environment's own packages.
#    A local version label (torch's +cpu) is dropped: `==2.13.0` matches the CPU and CUDA builds.
candidate="$WORK/constraints.txt"
{
  echo "# The versions the test suite and CI passed with (CPython 3.11, Linux x86-64)."
  echo "# Installed by scripts/setup.sh with pip -c; refreshed by scripts/refresh_pins.sh. Do not edit by hand."
  "$PYTHON" -m pip freeze --exclude-editable --disable-pip-version-check | sed -E 's/^([^=]+==[^+]+)\+.*/\1/'
  echo "# The documentation build (scripts/docs.sh, its own environment build/docs-venv)."
  purelib="$(build/docs-venv/bin/python -c 'import sysconfig; print(sysconfig.get_path("purelib"))')"
  build/docs-venv/bin/python -m pip freeze --path "$purelib" --disable-pip-version-check
} > "$candidate"
# The release tools (scripts/check_package.sh) on the pins so far: only the packages those lack are added.
"${BASE_PYTHON:-python3}" -m venv "$WORK/tools"
mapfile -t TOOLS < <("$PYTHON" -c 'import tomllib
print("\n".join(tomllib.load(open("pyproject.toml", "rb"))["project"]["optional-dependencies"]["release"]))')
"$WORK/tools/bin/python" -m pip install -q --disable-pip-version-check -c "$candidate" "${TOOLS[@]}"
pinned="$(grep -v '^#' "$candidate" | cut -d= -f1 | tr 'A-Z_.' 'a-z--')"
{
  echo "# The release tools (scripts/check_package.sh, an environment of their own): what the others lack."
  "$WORK/tools/bin/python" -m pip freeze --disable-pip-version-check \
    | while IFS= read -r line; do
        name="$(echo "${line%%==*}" | tr 'A-Z_.' 'a-z--')"
        grep -qx "$name" <<< "$pinned" || echo "$line"
      done
} >> "$candidate"
duplicated="$(grep -v '^#' "$candidate" | cut -d= -f1 | tr 'A-Z_' 'a-z-' | sort | uniq -d)"
if [ -n "$duplicated" ]; then
  echo "refresh_pins: the main and the docs environments hold different versions of: $duplicated" >&2
  exit 1
fi

# 3. The suite, the docs and the package check on exactly these pins; written only if all pass.
CONSTRAINTS="$candidate" bash scripts/test.sh "$@"
CONSTRAINTS="$candidate" bash scripts/docs.sh >/dev/null
CONSTRAINTS="$candidate" bash scripts/check_package.sh
cp "$candidate" "$ROOT/constraints.txt"
echo "refresh_pins: constraints.txt rewritten; review it with git diff constraints.txt"
