#!/usr/bin/env bash
# Set-up and entry points for a fresh machine with only Python 3.11.
#   bash dev.sh demo   # make .venv, install, run every scenario headless into out/demo
#   bash dev.sh test   # make .venv, install with the test extra, run the whole test suite
# Both are idempotent: the virtual environment is made once and reused.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"
PY=${PYTHON:-python3.11}
command -v "$PY" >/dev/null 2>&1 || PY=python3
VENV=${TORO_VENV:-.venv}

setup() {
  if [ ! -x "$VENV/bin/python" ]; then
    "$PY" -m venv "$VENV"
    "$VENV/bin/python" -m pip install --quiet --upgrade pip
  fi
  "$VENV/bin/python" -m pip install --quiet -e ".[test]"
}

case "${1:-}" in
  demo)
    setup
    shift
    exec "$VENV/bin/python" -m toro_balance.demo "$@"
    ;;
  test)
    setup
    shift
    export DRAKE_DEPRECATION_RUNTIME_SEVERITY=error
    exec "$VENV/bin/python" -m pytest -q "$@"
    ;;
  *)
    echo "usage: bash dev.sh demo|test [args]" >&2
    exit 2
    ;;
esac
