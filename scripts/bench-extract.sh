#!/usr/bin/env bash
# Extract benchmark (docs/benchmarks.md): ghlog vs a Python extractor, side by side.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/python bench/extract_bench.py "$@"
