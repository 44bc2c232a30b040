#!/usr/bin/env bash
# Builds every fuzz target of fuzz/ on the stable toolchain with libFuzzer's coverage
# instrumentation (sanitizer-coverage; no address sanitizer, which needs nightly) and runs each
# for a short, bounded time on a seed corpus of generated logs and label PNGs:
#   bash scripts/fuzz-smoke.sh [SECONDS_PER_TARGET]      (default 15)
# A crash fails the script and leaves its input in fuzz/artifacts/<target>/ (docs/fuzzing.md).
# CI runs it; longer hunts: cargo fuzz (docs/fuzzing.md).
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-15}
targets=(decode_image read_mcap record_reader label_png)
export RUSTFLAGS="--cfg fuzzing -Cpasses=sancov-module -Cllvm-args=-sanitizer-coverage-level=4 \
-Cllvm-args=-sanitizer-coverage-inline-8bit-counters -Cllvm-args=-sanitizer-coverage-pc-table \
-Cllvm-args=-sanitizer-coverage-trace-compares -Cdebug-assertions -Coverflow-checks"
# Its own target directory: other flags than the workspace's builds.
export CARGO_TARGET_DIR=target/fuzz
cargo build --release --quiet --manifest-path fuzz/Cargo.toml --bins
# Seeds: small valid logs of every family and encoding, and label PNGs (grey, palette, RGB).
seeds=target/fuzz/seeds
if [ ! -d "$seeds/logs" ]; then
  rm -rf "$seeds"
  cargo run --release --quiet -p ghlog-fixtures -- --out "$seeds/gen" --all --frames 2 --width 16 --height 12 >/dev/null
  mkdir -p "$seeds/logs" "$seeds/labels"
  find "$seeds/gen" -name '*.mcap' -exec cp {} "$seeds/logs/" \;
  find "$seeds/gen" -name '*.png' | head -20 | xargs -I{} cp {} "$seeds/labels/"
fi
for t in "${targets[@]}"; do
  case $t in
    label_png) seed=$seeds/labels ;;
    decode_image) seed=$seeds/labels ;;
    *) seed=$seeds/logs ;;
  esac
  corpus=target/fuzz/corpus/$t
  mkdir -p "$corpus" "fuzz/artifacts/$t"
  echo "fuzz $t: ${secs}s"
  target/fuzz/release/$t "$corpus" "$seed" -max_total_time="$secs" -rss_limit_mb=2048 \
    -artifact_prefix="fuzz/artifacts/$t/" -print_final_stats=1 2>"target/fuzz/$t.log" \
    || { tail -40 "target/fuzz/$t.log" >&2; echo "fuzz $t found a crash: fuzz/artifacts/$t/" >&2; exit 1; }
  grep -E "^stat::number_of_executed_units" "target/fuzz/$t.log" | sed "s/^/  /"
done
