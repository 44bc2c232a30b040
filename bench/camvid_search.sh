#!/usr/bin/env bash
# One row of the recipe search on the CamVid split (docs/experiments.md, "The recipe search"):
# the target trained on the three train logs' pseudo-labels with one set of `ghlog train`
# options, chosen by a validation block that is kept out of training, then scored on the
# held-out Seq05VD test log.
#   bench/camvid_search.sh DATA WEIGHTS OUT NAME FUSION [ghlog train options...]
# DATA: the split's folder (as bench/camvid_split.sh). WEIGHTS: the source weights; the target
#   starts from the Cityscapes ESPNetv2 s=2.0 among them.
# OUT: the search's directory, shared by its rows: the source models as ONNX, the train logs'
#   pseudo-labels per fusion rule, the sources' own test scores (`sources.txt`), and a
#   directory per row (`NAME/`, with `train.json`, `test.txt` and `row.json`).
# FUSION: `unanimity`, `majority` or `soft` (`ghlog pseudolabel --fusion`), or `hand` for the
#   supervised reference (the train logs' hand labels in place of pseudo-labels).
# The validation block: the last 40 frames (40 s) of train_0016E5, with their hand labels; the
# target trains on the other 327 frames (`--end 163.5s`, which only that log is longer than)
# and `--keep best` (unless the row gives `--keep`) keeps the round with the best validation
# mIoU. Seq05VD is scored once, at the end, and chooses nothing.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ $# -lt 5 ]; then
  echo "usage: bench/camvid_search.sh DATA WEIGHTS OUT NAME FUSION [ghlog train options...]" >&2
  exit 2
fi
DATA=$1 WEIGHTS=$2 OUT=$3 NAME=$4 FUSION=$5
shift 5
BIN=${GHLOG:-target/release/ghlog}
INIT=$WEIGHTS/espnetv2_s2.0_city_512x256.safetensors
[ -f "$INIT" ] || INIT=$WEIGHTS/espnetv2_s_2.0_city_512x256.pth
TRAIN=(train_0001TP train_0006R0 train_0016E5)
LOGS=("${TRAIN[@]/#/$DATA/}")
TEST=$DATA/test_Seq05VD.mcap
mkdir -p "$OUT"
[ -f "$OUT/models/models.json" ] || bash scripts/import-real-models.sh "$WEIGHTS" "$OUT/models" >/dev/null

# The validation block's hand labels.
if [ ! -d "$OUT/val-labels" ]; then
  mkdir -p "$OUT/val-labels.tmp"
  ls "$DATA/labels/train_0016E5" | sort | tail -40 | while read -r f; do
    ln -sf "$(realpath "$DATA/labels/train_0016E5/$f")" "$OUT/val-labels.tmp/$f"
  done
  mv "$OUT/val-labels.tmp" "$OUT/val-labels"
fi

# The train logs' pseudo-labels by this fusion rule, once (the hand-label row takes the
# unanimity ones for their frames and replaces every label by hand).
PL=$OUT/pl-$FUSION
[ "$FUSION" = hand ] && PL=$OUT/pl-unanimity
if [ ! -d "$PL" ]; then
  rule=$FUSION
  [ "$FUSION" = hand ] && rule=unanimity
  "$BIN" pseudolabel --models "$OUT/models/models.json" --fusion "$rule" -q \
    "${LOGS[@]/%/.mcap}" -o "$PL.tmp" 2>/dev/null || true
  for t in "${TRAIN[@]}"; do [ -f "$PL.tmp/$t.pseudo.mcap" ] || { echo "pseudolabel failed" >&2; exit 1; }; done
  mv "$PL.tmp" "$PL"
fi
hand=()
if [ "$FUSION" = hand ]; then
  mkdir -p "$OUT/train-labels"
  for t in "${TRAIN[@]}"; do
    ls "$DATA/labels/$t" | sort | { [ "$t" = train_0016E5 ] && head -164 || cat; } | while read -r f; do
      ln -sf "$(realpath "$DATA/labels/$t/$f")" "$OUT/train-labels/$f"
    done
  done
  hand=(--labels "$OUT/train-labels")
fi

# The sources without adaptation and their fusion on the test log, once.
if [ ! -f "$OUT/sources.txt" ]; then
  "$BIN" pseudolabel --models "$OUT/models/models.json" --fusion unanimity --keep-sources -q \
    "$TEST" -o "$OUT/test-sources.mcap" --overwrite 2>/dev/null
  preds=(--pred "fused=$OUT/test-sources.mcap:/camera/image_raw/pseudolabel")
  for s in cityscapes camvid greenhouse; do
    preds+=(--pred "$s=$OUT/test-sources.mcap:/camera/image_raw/source/$s")
  done
  "$BIN" score --gt "$DATA/labels/test_Seq05VD" "${preds[@]}" > "$OUT/sources.txt.tmp"
  mv "$OUT/sources.txt.tmp" "$OUT/sources.txt"
fi

# The row: train (resumed when its directory holds a killed run), then the test log.
ROW=$OUT/$NAME
resume=()
[ -f "$ROW/checkpoint.json" ] && resume=(--resume)
# `--keep best` unless the row says which round to keep.
keep=(--keep best)
[[ " $* " == *" --keep "* ]] && keep=()
start=$(date +%s)
"$BIN" train "$PL"/train_*.pseudo.mcap --end 163.5s --init "$INIT" \
  --val "$OUT/val-labels" --val-frames "$PL/train_0016E5.pseudo.mcap" "${keep[@]}" \
  "${hand[@]}" "${resume[@]}" -o "$ROW" -q --json "$@" > "$ROW.train.json.tmp"
mv "$ROW.train.json.tmp" "$ROW/train.json.out"
seconds=$(($(date +%s) - start))
"$BIN" segment --model "$ROW/target.onnx" "$TEST" -o "$ROW/test.segment.mcap" -q --overwrite 2>/dev/null
"$BIN" score --gt "$DATA/labels/test_Seq05VD" \
  --pred "target=$ROW/test.segment.mcap:/camera/image_raw/segmentation" --json > "$ROW/test.json"
"$BIN" score --gt "$DATA/labels/test_Seq05VD" \
  --pred "target=$ROW/test.segment.mcap:/camera/image_raw/segmentation" > "$ROW/test.txt"
.venv/bin/python - "$ROW" "$seconds" "$FUSION" "$*" <<'PY'
import json, pathlib, sys
row, seconds, fusion, opts = pathlib.Path(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4]
report = json.loads((row / "train.json.out").read_text())
test = json.loads((row / "test.json").read_text())
miou = test["predictions"][0]["miou"]
curve = [r.get("val_miou") for r in report.get("rounds", [])]
out = {"name": row.name, "fusion": fusion, "options": opts, "train_seconds": seconds,
       "kept": report.get("kept"), "val_curve": curve, "test_miou": miou}
(row / "row.json").write_text(json.dumps(out, indent=1))
print(f"{row.name}: test mIoU {100 * miou:.1f}, kept {report.get('kept', {}).get('round')}, "
      f"val {[round(100 * v, 1) if v is not None else None for v in curve]}, {seconds} s")
PY
