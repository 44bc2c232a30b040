#!/usr/bin/env bash
# The method on a public benchmark (docs/experiments.md, "CamVid split"): CamVid's train split as
# three ROS 2 logs (367 frames) pseudo-labelled by the three real source models and trained on,
# Seq05VD (171 frames) the held-out test log, every frame hand-labelled in the target classes.
#   bench/camvid_split.sh [--quick] DATA WEIGHTS OUT
# DATA: the split's folder (train_0001TP.mcap, train_0006R0.mcap, train_0016E5.mcap,
#   test_Seq05VD.mcap and labels/<log name>/<log_time_ns>.png).
# WEIGHTS: the downloaded source weights (README.md, "Source models"); the target starts from
#   the Cityscapes ESPNetv2 s=2.0 among them (`--init`), as the paper starts from a pretrained model.
# OUT: the study's directory (a rerun reuses finished cells).
# The full run: the sources-and-fusion table (bench/camvid-split.json) with the supervised row
# (the target trained on the train split's hand labels), at the schedule below. `--quick`: one
# train log's first 16 frames, the first 10 test frames, `experiment --quick` training at
# `lr=2e-3` (bench/camvid-split-quick.json: the sources without adaptation, all three fused by
# unanimity from the pretrained weights and from random weights), about a minute on two cores;
# it checks that the table is written and that the target from the pretrained weights beats the
# one from random weights.
# Without DATA (the split is test data, not shipped), the CI variant skips, saying so.
set -euo pipefail
cd "$(dirname "$0")/.."
quick=false
if [ "${1:-}" = --quick ]; then quick=true; shift; fi
if [ $# -ne 3 ]; then
  echo "usage: bench/camvid_split.sh [--quick] DATA WEIGHTS OUT" >&2
  exit 2
fi
DATA=$1 WEIGHTS=$2 OUT=$3
if [ ! -f "$DATA/test_Seq05VD.mcap" ]; then
  if $quick && [ "${GHLOG_REQUIRE_SHARED:-}" != 1 ]; then
    echo "SKIPPED: no CamVid split in $DATA" >&2
    exit 0
  fi
  echo "error: $DATA holds no test_Seq05VD.mcap (the CamVid split)" >&2
  exit 1
fi
BIN=${GHLOG:-target/release/ghlog}
[ -x "$BIN" ] || cargo build --release --quiet -p ghlog
INIT=$WEIGHTS/espnetv2_s2.0_city_512x256.safetensors
[ -f "$INIT" ] || INIT=$WEIGHTS/espnetv2_s_2.0_city_512x256.pth
mkdir -p "$OUT"
# The source models as ONNX, once.
[ -f "$OUT/models/models.json" ] || bash scripts/import-real-models.sh "$WEIGHTS" "$OUT/models" >/dev/null
common=(--models "$OUT/models/models.json" --test "$DATA/test_Seq05VD.mcap"
  --gt "$DATA/labels/test_Seq05VD" --init "$INIT")
if $quick; then
  # `--quick` training at a learning rate for 24 steps (2e-3): from the pretrained weights
  # against random weights, the same seed.
  "$BIN" experiment --spec bench/camvid-split-quick.json "${common[@]}" \
    --train "$DATA/train_0001TP.mcap" --train-end 15.5s --test-end 9.5s --quick \
    --train-opt lr=2e-3 -o "$OUT/study" >/dev/null 2>"$OUT/study.log" || { tail -20 "$OUT/study.log" >&2; exit 1; }
  # The table is there, and the target from the pretrained weights beats random weights.
  .venv/bin/python - "$OUT/study" <<'PY'
import json, pathlib, sys
study = pathlib.Path(sys.argv[1])
table = (study / "table.md").read_text()
cells = {c["name"]: c for c in json.loads((study / "results.json").read_text())["cells"]}
for row in ["all three", "all three, random init", "camvid (no adapt)"]:
    assert f"| {row} |" in table, f"table.md has no row `{row}`"
pre, rnd = cells["all three"]["score"]["miou"], cells["all three, random init"]["score"]["miou"]
print(f"camvid-split --quick: all three from --init {100 * pre:.1f} mIoU, from random weights {100 * rnd:.1f}")
assert pre > rnd, "the target from the pretrained weights does not beat random weights"
PY
else
  # The training logs' hand labels in one folder (their log times are distinct across logs).
  mkdir -p "$OUT/train-labels"
  for f in "$DATA"/labels/train_*/*.png; do
    ln -sf "$(realpath "$f")" "$OUT/train-labels/$(basename "$f")"
  done
  # The recipe, `ghlog train`'s defaults (`--schedule recipe`, docs/experiments.md, "The recipe
  # search"): ESPNetv2 s=2.0 at 480x256, 10 rounds of 1 epoch (46 steps of 8 images each), no
  # label update (measured better than one), Adam at a fixed 5e-4.
  "$BIN" experiment --spec bench/camvid-split.json "${common[@]}" \
    --train "$DATA"/train_0001TP.mcap "$DATA"/train_0006R0.mcap "$DATA"/train_0016E5.mcap \
    --train-gt "$OUT/train-labels" -o "$OUT/study"
fi
