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
# Three source models (built in code, three label spaces), fused into pseudo-labels.
"$BIN/ghlog" pseudolabel "$LOG" --models demo/logs/models/models.json --keep-sources --maps \
  -o demo/run.pseudo.mcap --export demo/dataset
# How good are they? Each source alone and fused, against the hand labels.
P=demo/run.pseudo.mcap
"$BIN/ghlog" score --gt demo/logs/labels \
  --pred "fused=$P:/camera/image_raw/pseudolabel" \
  --pred "camvid=$P:/camera/image_raw/source/camvid" \
  --pred "cityscapes=$P:/camera/image_raw/source/cityscapes" \
  --pred "forest=$P:/camera/image_raw/source/forest" --plot demo/score.png
# Train a small target model on the pseudo-labels (a short CPU run; `ghlog train`'s defaults
# are the recipe measured on CamVid, docs/experiments.md, and `--schedule paper` the paper's),
# run it over the log and score it. The
# paper starts the target from a pretrained model: with GHLOG_INIT set to the Cityscapes
# ESPNetv2 weights (README.md, "Source models") the demo does too, at their scale s=2.0;
# without, it trains from random weights and `ghlog train` says so.
if [ -n "${GHLOG_INIT:-}" ]; then
  init=(--init "$GHLOG_INIT" --scale 2.0)
else
  init=(--scale 0.5)
fi
"$BIN/ghlog" train demo/dataset -o demo/train --val demo/logs/labels "${init[@]}" --input 128x96 \
  --rounds 2 --epochs 2 --lr 2e-3 --batch 4
"$BIN/ghlog" segment "$LOG" --model demo/train/target.onnx -o demo/run.segment.mcap
"$BIN/ghlog" score --gt demo/logs/labels \
  --pred "pseudolabels=$P:/camera/image_raw/pseudolabel" \
  --pred "target=demo/run.segment.mcap:/camera/image_raw/segmentation"
echo
echo "frames: demo/frames/  pseudo-labelled log: demo/run.pseudo.mcap (open it in Foxglove with docs/foxglove-layout.json)"
echo "training dataset: demo/dataset/  hand labels: demo/logs/labels/  score plot: demo/score.png"
echo "trained model: demo/train/target.onnx  its labels: demo/run.segment.mcap"
