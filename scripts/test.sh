#!/usr/bin/env bash
# The whole test suite: installs what it needs (scripts/setup.sh, with the annotation tools and
# the viewer the tests check against), then runs every test of the workspace. Interop tests must
# run here, not skip.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh --tools
export GHLOG_REQUIRE_INTEROP=1
cargo test --workspace --release
