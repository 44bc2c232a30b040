#!/usr/bin/env bash
# The whole test suite: installs what it needs (scripts/setup.sh, with the annotation tools and
# the viewer the tests check against), then runs every test of the workspace. Interop tests must
# run here, not skip.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh --tools
export GHLOG_REQUIRE_INTEROP=1
# One thread per ghlog process (the default of every command's `--threads`): the tests run as
# many at a time as there are cores, and two trainers of two libtorch threads each on two cores
# ran 4.5x slower each than one alone (OpenMP's workers spin on the cores the other needs;
# docs/ci.md). Set GHLOG_THREADS to override.
export GHLOG_THREADS=${GHLOG_THREADS:-1}
cargo test --workspace --release
