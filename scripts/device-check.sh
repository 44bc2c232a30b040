#!/usr/bin/env bash
# The GPU check (docs/benchmarks.md, "Training on an NVIDIA GPU"): on a machine with an NVIDIA
# GPU and the checkout set up (scripts/setup.sh: libtorch with its CUDA libraries in .torch/),
# prints the GPU, trains briefly on `--device cuda` (a generated log's pseudo-labels, two
# epochs, checked end to end: the ONNX model exists and its report has a finite loss), then runs
# the training benchmark on the GPU: ghlog's libtorch engine against the PyTorch reference step
# side by side when EDGENETS names a checkout of ShigemichiMatsuzaki/EdgeNets.
#
#   bash scripts/device-check.sh            # on the GPU machine
#   bash scripts/device-check.sh --dry-run  # anywhere: checks the pieces exist, prints the plan
#
# Environment: EDGENETS (the PyTorch reference's model code), FRAMES (default 32), REPEAT
# (default 3), DEVICE (default cuda).
set -euo pipefail
cd "$(dirname "$0")/.."
DRY=0
[ "${1:-}" = "--dry-run" ] && DRY=1
DEVICE=${DEVICE:-cuda}
FRAMES=${FRAMES:-32}
REPEAT=${REPEAT:-3}
BIN=target/release

need() {
  if [ ! -e "$1" ]; then
    echo "device-check: missing $1 ($2)" >&2
    exit 1
  fi
}
need .torch/torch/lib/libtorch_cuda.so "run scripts/setup.sh: libtorch with CUDA"
need "$BIN/ghlog" "run scripts/setup.sh: the build"
need "$BIN/ghlog-torch-train" "run scripts/setup.sh: the libtorch trainer"
need "$BIN/ghlog-fixtures" "run scripts/setup.sh: the build"

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
plan=(
  "$BIN/ghlog-fixtures --out $work/logs --frames 16 --width 640 --height 480 --encoding jpeg"
  "$BIN/ghlog pseudolabel $work/logs/greenhouse_ros2_jpeg.mcap --models $work/logs/models/models.json -o $work/p.mcap --export $work/ds"
  "$BIN/ghlog train $work/ds -o $work/train --device $DEVICE --rounds 1 --epochs 2 --batch 8"
  ".venv/bin/python bench/train_bench.py --device $DEVICE --frames $FRAMES --repeat $REPEAT --engines libtorch ${EDGENETS:+--edgenets $EDGENETS}"
)
if [ "$DRY" = 1 ]; then
  echo "device-check (dry run): the pieces are there; on a GPU machine it runs:"
  printf '  %s\n' "${plan[@]}"
  # The trainer starts and answers for the device: on a machine without a GPU, a clear error
  # (exit 1), never a silent CPU run.
  set +e
  msg=$("$BIN/ghlog" train "$work" -o "$work/none" --device "$DEVICE" 2>&1)
  rc=$?
  set -e
  echo "  ghlog train --device $DEVICE here: exit $rc: $(echo "$msg" | tail -1)"
  if ! command -v nvidia-smi >/dev/null; then
    if [ "$rc" != 1 ] || ! echo "$msg" | grep -q "no CUDA device is usable"; then
      echo "device-check: expected a clear error for --device $DEVICE without a GPU" >&2
      exit 1
    fi
  fi
  exit 0
fi

command -v nvidia-smi >/dev/null && nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv
for step in "${plan[@]:0:3}"; do
  echo "+ $step"
  $step
done
python3 - "$work/train/train.json" <<'PY'
import json, math, sys
r = json.load(open(sys.argv[1]))
e = r["history"][-1]
assert math.isfinite(e["loss"]), e
print(f"trained on the GPU: last epoch loss {e['loss']:.4f}, "
      f"{e['images'] / e['seconds']:.1f} images/s (tiny run, includes warm-up)")
PY
test -s "$work/train/target.onnx"
echo "+ ${plan[3]}"
${plan[3]}
