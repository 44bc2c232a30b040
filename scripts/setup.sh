#!/usr/bin/env bash
# Installs what ghlog's tests, demo and benchmarks need, into the checkout: a Python virtual
# environment `.venv` with the interop packages (requirements-dev.txt), the ONNX Runtime library
# in `.ort/` (from the onnxruntime wheel), then builds the workspace.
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
# ONNX Runtime for inference: the library from the onnxruntime wheel, loaded at run time by
# ghlog (ort's load-dynamic); nothing is downloaded from anywhere but PyPI.
ORT_VERSION=1.32.0
if [ ! -f .ort/onnxruntime/capi/libonnxruntime.so.$ORT_VERSION ]; then
  rm -rf .ort
  .venv/bin/pip install --quiet --disable-pip-version-check --no-deps --target .ort "onnxruntime==$ORT_VERSION"
fi
cargo build --release --quiet --workspace
