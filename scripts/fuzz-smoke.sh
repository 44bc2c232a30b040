#!/usr/bin/env bash
# Builds every fuzz target of fuzz/ on the stable toolchain with libFuzzer's coverage
# instrumentation (sanitizer-coverage; no address sanitizer, which needs nightly) and runs each
# for a fixed number of inputs from a fixed seed (the same run every time, so CI does not fail
# by chance) on a seed corpus of generated logs and label PNGs:
#   bash scripts/fuzz-smoke.sh [SCALE]      (default 1: about 5-10 s a target on 2 cores)
# A crash fails the script and leaves its input in fuzz/artifacts/<target>/ (docs/fuzzing.md).
# CI runs it; longer hunts: cargo fuzz (docs/fuzzing.md).
set -euo pipefail
cd "$(dirname "$0")/.."
scale=${1:-1}
targets=(decode_image read_mcap record_reader label_png video_units)
# Inputs per target at scale 1 (the MCAP targets run about 2,500 inputs/s, video_units about
# 3,000 (FFmpeg decodes each), the others 30-90k).
declare -A runs=([decode_image]=400000 [read_mcap]=15000 [record_reader]=15000 [label_png]=200000
  [video_units]=30000)
flags="--cfg fuzzing -Cpasses=sancov-module -Cllvm-args=-sanitizer-coverage-level=4 \
-Cllvm-args=-sanitizer-coverage-inline-8bit-counters -Cllvm-args=-sanitizer-coverage-pc-table \
-Cllvm-args=-sanitizer-coverage-trace-compares -Cdebug-assertions -Coverflow-checks"
# Its own target directory: other flags than the workspace's builds. An explicit --target keeps
# the flags off build scripts and proc macros (as cargo-fuzz does).
host=$(rustc -vV | sed -n 's/^host: //p')
RUSTFLAGS="$flags" CARGO_TARGET_DIR=target/fuzz \
  cargo build --release --quiet --manifest-path fuzz/Cargo.toml --bins --target "$host"
# Seeds: small valid logs of every family and encoding and of the other storages, label PNGs
# (grey, palette, RGB) and short video streams, made
# anew each run, and an empty corpus for each target: the same inputs every run.
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
seeds=$work/seeds
cargo run --release --quiet -p ghlog-fixtures -- --out "$seeds/gen" --all --frames 2 --width 16 --height 12 >/dev/null
mkdir -p "$seeds/logs" "$seeds/labels"
find "$seeds/gen" -name '*.mcap' -exec cp {} "$seeds/logs/" \;
find "$seeds/gen" -name '*.png' | sort | head -20 | xargs -I{} cp {} "$seeds/labels/"
# The other storages every reader takes (sniffed by their first bytes whatever their name): ROS 1
# bags (plain, bz2, lz4 chunks, one cut short) and ROS 2 sqlite3 files, one frame each, written by
# rosbags (the project's .venv; without it the seeds are MCAP only, said so).
if .venv/bin/python -c 'import rosbags' 2>/dev/null; then
  .venv/bin/python tests/interop/other_bags.py write "$seeds/bags" 1 >/dev/null
  find "$seeds/bags" \( -name '*.bag' -o -name '*.db3' \) -exec cp {} "$seeds/logs/" \;
else
  echo "fuzz: no .venv with rosbags (bash scripts/setup.sh): seeds without ROS 1 and sqlite3 bags"
fi
# Short real video streams of each codec, made by FFmpeg's encoders through PyAV (the .venv;
# without it the video target starts from nothing, said so).
mkdir -p "$seeds/video"
if .venv/bin/python -c 'import av' 2>/dev/null; then
  .venv/bin/python tests/interop/video_seeds.py "$seeds/video" >/dev/null 2>&1
else
  echo "fuzz: no .venv with PyAV (bash scripts/setup.sh): video_units without seed streams"
fi
for t in "${targets[@]}"; do
  case $t in
    label_png) seed=$seeds/labels ;;
    decode_image) seed=$seeds/labels ;;
    video_units) seed=$seeds/video ;;
    *) seed=$seeds/logs ;;
  esac
  corpus=$work/corpus/$t
  mkdir -p "$corpus" "fuzz/artifacts/$t"
  n=$((runs[$t] * scale))
  echo "fuzz $t: $n inputs"
  # The MCAP limits of docs/fuzzing.md: a huge declared string length is a large *virtual*
  # reservation in the mcap crate, not a crash.
  # An input that runs 10 s is a hang (every target does an input in milliseconds): a failure
  # with its input, not a stalled CI.
  "target/fuzz/$host/release/$t" "$corpus" "$seed" -runs="$n" -seed=1 -max_len=65536 \
    -rss_limit_mb=6000 -malloc_limit_mb=4300 -timeout=10 \
    -artifact_prefix="fuzz/artifacts/$t/" -print_final_stats=1 2>"target/fuzz/$t.log" \
    || { tail -40 "target/fuzz/$t.log" >&2; echo "fuzz $t found a crash: fuzz/artifacts/$t/" >&2; exit 1; }
  grep -E "^stat::number_of_executed_units" "target/fuzz/$t.log" | sed "s/^/  /"
done
