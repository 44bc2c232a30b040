#!/usr/bin/env bash
# Training benchmark (docs/benchmarks.md): ghlog train on the CPU at 480x256, batch 8.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh >/dev/null
.venv/bin/python bench/train_bench.py "$@"
