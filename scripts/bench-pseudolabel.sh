#!/usr/bin/env bash
# Pseudolabel benchmark (docs/benchmarks.md): ghlog vs pure inference vs a Python pipeline.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo build --release -p ghlog-pseudolabel --example infer_loop
.venv/bin/python bench/pseudolabel_bench.py "$@"
