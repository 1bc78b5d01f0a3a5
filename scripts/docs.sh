#!/usr/bin/env bash
# Build the documentation site (Sphinx) into build/docs/html and run the tutorial's code
# (sphinx.ext.doctest), offline and with warnings as errors. Extra arguments go to both
# sphinx-build runs.
#
# Sphinx and its extensions (the `docs` extra of pyproject.toml) go into their own virtual
# environment, build/docs-venv, which also sees every package of the environment that
# scripts/setup.sh installs into: their docutils never replaces the one already installed there.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/python.sh
bash scripts/setup.sh

VENV=build/docs-venv
if [ ! -x "$VENV/bin/python" ]; then
  "$PYTHON" -m venv "$VENV"
  # Process the parent environment's site directories (and their .pth files) after the venv's own.
  "$PYTHON" -c 'import sys; print("import site; " + "; ".join(
    f"site.addsitedir({p!r})" for p in sys.path if p.endswith(("site-packages", "dist-packages"))))' \
    > "$("$VENV/bin/python" -c 'import sysconfig; print(sysconfig.get_path("purelib"))')/parent-environment.pth"
fi
mapfile -t DOCS_DEPS < <("$VENV/bin/python" -c 'import tomllib
print("\n".join(tomllib.load(open("pyproject.toml", "rb"))["project"]["optional-dependencies"]["docs"]))')
CONSTRAINTS="${CONSTRAINTS-constraints.txt}"   # the pins of setup.sh (constraints.txt lists the docs' too)
PIN=()
[ -n "$CONSTRAINTS" ] && PIN=(-c "$CONSTRAINTS")
"$VENV/bin/python" -m pip install -q --disable-pip-version-check --no-warn-conflicts "${PIN[@]}" "${DOCS_DEPS[@]}"

export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
export MUJOCO_GL="${MUJOCO_GL:-egl}"
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
# A clean build: no generated API page outlives the object it documents.
rm -rf build/docs docs/api/generated docs/api/_pages
SPHINX=("$VENV/bin/python" -m sphinx -W --keep-going -q -d build/docs/doctrees "$@" docs)
start=$SECONDS
"${SPHINX[@]}" -b html build/docs/html
"${SPHINX[@]}" -b doctest build/docs/doctest   # the tutorial's testcode blocks, nothing else
echo "docs: build/docs/html/index.html ($((SECONDS - start)) s; tutorial: build/docs/doctest/output.txt)"
