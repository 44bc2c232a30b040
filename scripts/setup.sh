#!/usr/bin/env bash
# Installs what ghlog's demo, tests and benchmarks need, into the checkout: a Python virtual
# environment `.venv` with the interop packages (requirements-dev.txt), with `--tools` (the
# tests: scripts/test.sh) Label Studio and datumaro in environments of their own
# (requirements-annotation.txt) and rerun-sdk in one too (requirements-viewer.txt), the ONNX
# Runtime library
# in `.ort/` (from the onnxruntime wheel), libtorch in `.torch/` (from the torch wheel, for the
# training engine and the PyTorch reference benchmark), then builds the workspace.
# Idempotent: a second run only checks. Packages are installed by uv (from PyPI, into `.venv`
# first), which downloads in parallel and links from its cache (docs/ci.md: the label-studio venv
# 23 s instead of about 80 s with pip, the torch wheel 52 s instead of 2 min 26 s; seconds from
# uv's cache).
set -euo pipefail
cd "$(dirname "$0")/.."

PY=${PYTHON:-python3}
UV_VERSION=0.13.15
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
if ! .venv/bin/uv --version 2>/dev/null | grep -qx "uv $UV_VERSION"; then
  .venv/bin/pip install --quiet --disable-pip-version-check "uv==$UV_VERSION"
fi
uv() { .venv/bin/uv --quiet "$@"; }
if ! .venv/bin/python -c "import mcap, mcap_ros2, rosbags, foxglove, numpy, PIL" 2>/dev/null \
   || ! cmp -s requirements-dev.txt .venv/.installed-requirements; then
  uv pip install --python .venv/bin/python -r requirements-dev.txt
  cp requirements-dev.txt .venv/.installed-requirements
fi
# The annotation tools export-labels / import-labels are tested against (CVAT's format through
# datumaro; a real Label Studio server on loopback) and the viewer the outputs are checked
# against (rerun-sdk): one environment each, their pins conflict (1.0, 0.6 and 0.8 GB).
tools=()
[ "${1:-}" = --tools ] && tools=(label-studio datumaro rerun-sdk)
for tool in "${tools[@]}"; do
  venv=.venv-${tool//-/}
  pin=$(grep -hx "$tool==.*" requirements-annotation.txt requirements-viewer.txt)
  if ! grep -qx "$pin" "$venv/.installed" 2>/dev/null; then
    rm -rf "$venv"
    uv venv --python "$PY" "$venv"
    uv pip install --python "$venv/bin/python" "$pin"
    echo "$pin" > "$venv/.installed"
  fi
done
# ONNX Runtime for inference: the library from the onnxruntime wheel, loaded at run time by
# ghlog (ort's load-dynamic); nothing is downloaded from anywhere but PyPI.
ORT_VERSION=1.32.0
if [ ! -f .ort/onnxruntime/capi/libonnxruntime.so.$ORT_VERSION ]; then
  rm -rf .ort
  uv pip install --python .venv/bin/python --no-deps --target .ort "onnxruntime==$ORT_VERSION"
fi
# libtorch for `ghlog train` (crates/ghlog-torch links it; .cargo/config.toml points the build
# at `.torch/torch`): the torch wheel with its CUDA 13 libraries from PyPI, so that one build
# trains on the CPU and on NVIDIA GPUs (4.5 GB installed: 24 s from PyPI on this project's
# machines). 2.11.0 is the PyTorch that GPU nodes of this project's kind carry, so the trainer
# of the GPU bundle (scripts/device-check.sh --bundle) runs there on the node's own libtorch.
TORCH_VERSION=2.11.0
if ! grep -qx "$TORCH_VERSION" .torch/.installed-torch 2>/dev/null; then
  rm -rf .torch
  uv pip install --python .venv/bin/python --target .torch "torch==$TORCH_VERSION"
  echo "$TORCH_VERSION" > .torch/.installed-torch
fi
# FFmpeg's libraries for video (crates/ghlog-frames links libavcodec and libswscale through
# ffmpeg-next, whose bindings are generated with libclang at build time): Debian's packages.
ffmpeg_libs="libavcodec libavformat libavutil libswscale"
if ! pkg-config --exists $ffmpeg_libs 2>/dev/null || ! ldconfig -p 2>/dev/null | grep -q 'libclang[-.0-9]*\.so'; then
  packages="pkg-config libavcodec-dev libavformat-dev libavutil-dev libswscale-dev libclang-dev"
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $packages >/dev/null
  else
    echo "error: ghlog decodes video with FFmpeg's libraries; install them first:" >&2
    echo "  sudo apt-get install $packages     (Debian, Ubuntu)" >&2
    exit 1
  fi
fi
# Every crate of the lock file, for every platform: the licence test reads them all
# (`cargo metadata --offline`), not only those this machine builds.
cargo fetch --locked --quiet
cargo build --release --quiet --workspace
