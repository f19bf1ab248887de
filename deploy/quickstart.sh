#!/usr/bin/env bash
# RGS quick start: sets up .venv when needed (idempotent), then runs the demo or the tests.
#   bash deploy/quickstart.sh demo   # end-to-end demo on a simulated head; prints where output went
#   bash deploy/quickstart.sh test   # the whole test suite
#   bash deploy/quickstart.sh lint   # ruff (lint + format check) and mypy (strict on common/)
#   bash deploy/quickstart.sh setup  # only the set-up
# Needs Python >= 3.11 with pip and venv. Downloads no model at run time: every model used ships
# inside a package or is trained by the project and committed.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
VENV=${RGS_VENV:-$ROOT/.venv}
PY=${PYTHON:-python3}
STAMP=$VENV/.rgs-installed

setup() {
  if [ ! -x "$VENV/bin/python" ]; then
    echo "[rgs] creating $VENV"
    "$PY" -m venv "$VENV"
  fi
  local want
  want=$(cat pyproject.toml deploy/quickstart.sh | sha256sum | cut -d' ' -f1)
  if [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$want" ]; then
    return 0
  fi
  echo "[rgs] installing dependencies into $VENV"
  "$VENV/bin/python" -m pip install -q --upgrade pip
  # torch first, pinned: a bare or open-ended torch requirement can pull a multi-GB CUDA build
  "$VENV/bin/python" -m pip install -q "torch==2.13.0"
  "$VENV/bin/python" -m pip install -q -e ".[test,lint]"
  # mediapipe 0.10.21 is the last release whose wheel bundles its models; its declared
  # dependencies pull jax and the GUI OpenCV build, so it goes in without them (its runtime
  # needs are in pyproject.toml)
  "$VENV/bin/python" -m pip install -q --no-deps "mediapipe==0.10.21"
  echo "$want" > "$STAMP"
}

system_tools() {
  # espeak-ng and sox make test speech; install them where we may (CI runs as root)
  if ! command -v espeak-ng >/dev/null 2>&1 || ! command -v sox >/dev/null 2>&1; then
    if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
      echo "[rgs] installing espeak-ng and sox"
      apt-get update -qq >/dev/null && apt-get install -y -qq espeak-ng sox >/dev/null
    else
      echo "[rgs] note: espeak-ng/sox not found; speech tests will be skipped (apt-get install espeak-ng sox)"
    fi
  fi
}

case "${1:-}" in
  setup) setup ;;
  demo)
    setup
    shift
    "$VENV/bin/rgs" demo "$@"
    ;;
  lint)
    setup
    "$VENV/bin/ruff" check .
    "$VENV/bin/ruff" format --check .
    "$VENV/bin/mypy"
    ;;
  test)
    system_tools
    setup
    shift
    mkdir -p out
    "$VENV/bin/python" -m pytest -q --junitxml=out/test-report.xml "$@"
    echo "[rgs] test report written to $ROOT/out/test-report.xml"
    ;;
  *)
    echo "usage: bash deploy/quickstart.sh demo|test|lint|setup" >&2
    exit 2
    ;;
esac
