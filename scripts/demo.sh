#!/usr/bin/env bash
# The main job on a log the project generates itself: write a synthetic greenhouse log, show what
# it holds, and extract its camera frames. Output goes to demo/ (ignored by git).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
BIN=target/release
rm -rf demo
"$BIN/ghlog-fixtures" --out demo/logs --frames 50 --width 320 --height 240 --encoding jpeg
LOG=demo/logs/greenhouse_ros2_jpeg.mcap
"$BIN/ghlog" info "$LOG"
"$BIN/ghlog" extract "$LOG" -o demo/frames --format png
echo
echo "frames: demo/frames/camera_image_raw_compressed/  manifest: demo/frames/manifest.jsonl"
echo "hand labels: demo/logs/labels/"
