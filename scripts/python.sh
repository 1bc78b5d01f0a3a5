# Sourced by the other scripts: PYTHON, the interpreter they install into and run.
# $PYTHON when it is set; else python3 when a virtual environment is active; else the checkout's own
# .venv, made on first use (a Debian or Ubuntu system Python refuses pip installs: PEP 668).
if [ -z "${PYTHON:-}" ]; then
  if python3 -c 'import sys; sys.exit(sys.prefix == sys.base_prefix)'; then
    PYTHON=python3
  else
    if [ ! -x .venv/bin/python ]; then
      echo "scripts: no virtual environment is active: making .venv (activate it with: . .venv/bin/activate)" >&2
      python3 -m venv .venv
    fi
    PYTHON="$PWD/.venv/bin/python"
  fi
fi
if ! "$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 11))'; then
  echo "scripts: torchrl-r2 needs Python >= 3.11; $PYTHON is $("$PYTHON" -V 2>&1). Set PYTHON to another." >&2
  exit 1
fi
export PYTHON
