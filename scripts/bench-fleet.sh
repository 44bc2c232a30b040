#!/usr/bin/env bash
# Fleet benchmark (docs/benchmarks.md): sharded pseudolabel runs, plain processes and Ray.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh >/dev/null
.venv/bin/python bench/fleet_bench.py "$@"
