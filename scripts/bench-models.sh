#!/usr/bin/env bash
# Model benchmark (docs/benchmarks.md): the real source models (needs ../shared/models) in ONNX
# Runtime from ghlog and from Python, at 1 and 2 threads, with their multiply-adds per frame.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo build --release -p ghlog-pseudolabel --example infer_loop
.venv/bin/python bench/model_bench.py "$@"
