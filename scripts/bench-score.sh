#!/usr/bin/env bash
# Score benchmark (docs/benchmarks.md): ghlog score vs a numpy bincount scorer, side by side.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/python bench/score_bench.py "$@"
