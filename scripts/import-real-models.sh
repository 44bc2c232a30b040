#!/usr/bin/env bash
# Imports the real pretrained source models (safetensors from ../shared/models, or the folder
# given as $1) to ONNX in $2 (default models/real, ignored by git) and writes the models config
# for them, fixtures/real-models.json, beside them:
#   cityscapes  ESPNetv2 s=2.0, Cityscapes, 20 classes, 512x256, ImageNet statistics
#   camvid      ESPNet p=2 q=8, CamVid, 12 classes, 480x360, BGR, CamVid statistics
#   greenhouse  MS2PL ESPNetv2 s=2.0, 3 greenhouse classes (already the target space), 480x256
# Then: ghlog pseudolabel LOG --models models/real/models.json
set -euo pipefail
cd "$(dirname "$0")/.."
SRC=${1:-../shared/models}
OUT=${2:-models/real}
BIN=${GHLOG:-target/release/ghlog}
[ -x "$BIN" ] || cargo build --release --quiet -p ghlog
mkdir -p "$OUT"
"$BIN" model import "$SRC/espnetv2_s2.0_city_512x256.safetensors" --arch espnetv2 \
  --classes 20 --input 512x256 -o "$OUT/cityscapes.onnx"
"$BIN" model import "$SRC/espnet_p2_q8_camvid.safetensors" --arch espnet \
  --classes 12 --input 480x360 -o "$OUT/camvid.onnx"
"$BIN" model import "$SRC/ms2pl_espnetv2_s2.0_greenhouse3_no_norm.safetensors" --arch espnetv2 \
  --aux --classes 3 --input 480x256 -o "$OUT/greenhouse.onnx"
cp fixtures/real-models.json "$OUT/models.json"
echo "models config: $OUT/models.json"
