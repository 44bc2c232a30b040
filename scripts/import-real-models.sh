#!/usr/bin/env bash
# Imports the real pretrained source models to ONNX and writes their models config beside them.
#   scripts/import-real-models.sh DIR [OUT]
# DIR holds the downloaded weights, under their upstream names (README.md, "Source models":
# espnetv2_s_2.0_city_512x256.pth, espnet_p_2_q_8_camvid.pth,
# espnetv2_camvid_cityscapes_forest_best_iou_no_norm.pth) or as safetensors conversions
# (espnetv2_s2.0_city_512x256.safetensors, ...). OUT defaults to models/real (ignored by git).
#   cityscapes  ESPNetv2 s=2.0, Cityscapes, 20 classes, 512x256, ImageNet statistics
#   camvid      ESPNet p=2 q=8, CamVid, 12 classes, 480x360, BGR, CamVid statistics
#   greenhouse  MS2PL ESPNetv2 s=2.0, 3 greenhouse classes (already the target space), 480x256
# Then: ghlog pseudolabel LOG --models models/real/models.json
set -euo pipefail
cd "$(dirname "$0")/.."
if [ $# -lt 1 ]; then
  echo "usage: scripts/import-real-models.sh DIR [OUT]   (DIR: the downloaded weights; README.md, \"Source models\")" >&2
  exit 2
fi
SRC=$1
OUT=${2:-models/real}
BIN=${GHLOG:-target/release/ghlog}
[ -x "$BIN" ] || cargo build --release --quiet -p ghlog
# The first of the names that DIR holds.
weights() {
  for name in "$@"; do
    if [ -f "$SRC/$name" ]; then echo "$SRC/$name"; return; fi
  done
  echo "error: $SRC holds none of: $*" >&2
  exit 1
}
mkdir -p "$OUT"
"$BIN" model import "$(weights espnetv2_s_2.0_city_512x256.pth espnetv2_s2.0_city_512x256.safetensors)" \
  --arch espnetv2 --classes 20 --input 512x256 -o "$OUT/cityscapes.onnx" --overwrite
"$BIN" model import "$(weights espnet_p_2_q_8_camvid.pth espnet_p2_q8_camvid.safetensors)" \
  --arch espnet --classes 12 --input 480x360 -o "$OUT/camvid.onnx" --overwrite
"$BIN" model import "$(weights espnetv2_camvid_cityscapes_forest_best_iou_no_norm.pth ms2pl_espnetv2_s2.0_greenhouse3_no_norm.safetensors)" \
  --arch espnetv2 --aux --classes 3 --input 480x256 -o "$OUT/greenhouse.onnx" --overwrite
cp fixtures/real-models.json "$OUT/models.json"
echo "models config: $OUT/models.json"
