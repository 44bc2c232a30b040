#!/usr/bin/env bash
# The whole test suite: installs what it needs (scripts/setup.sh), then runs every test of the
# workspace. Interop tests must run here, not skip.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export GHLOG_REQUIRE_INTEROP=1
cargo test --workspace --release
