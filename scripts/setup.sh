#!/usr/bin/env bash
# Installs what ghlog's tests, demo and benchmarks need, into the checkout: a Python virtual
# environment `.venv` with the interop packages (requirements-dev.txt), then builds the workspace.
# Idempotent: a second run only checks.
set -euo pipefail
cd "$(dirname "$0")/.."

PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
if ! .venv/bin/python -c "import mcap, mcap_ros2, rosbags, foxglove, numpy, PIL" 2>/dev/null \
   || ! cmp -s requirements-dev.txt .venv/.installed-requirements; then
  .venv/bin/pip install --quiet --disable-pip-version-check -r requirements-dev.txt
  cp requirements-dev.txt .venv/.installed-requirements
fi
cargo build --release --quiet --workspace
