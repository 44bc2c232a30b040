#!/usr/bin/env bash
# The GPU check on a bare GPU node: no network, no Rust toolchain, only the node's own Python
# with PyTorch (and onnxruntime, for the pseudolabel figures). `scripts/device-check.sh --bundle
# DIR` copies this script into DIR as `run.sh` beside what it needs; on the node:
#   bash DIR/run.sh              # the GPU: --device cuda
#   bash DIR/run.sh --device cpu # the rehearsal (device-check.sh --dry-run runs it in CI)
# It prints the GPU; trains the bundled dataset briefly on the CPU and on the device from the same
# seed (the losses must agree, the ONNX model must exist and label the log); runs the training
# benchmark on the device (ghlog's step against the node's PyTorch running the reference step,
# with the authors' model code when the bundle has it, and PyTorch's mixed precision figure); and
# labels a generated log with the bundled models on the node's CPU cores through the node's
# onnxruntime library, against the pure inference loop on the same cores.
# Environment: GHLOG_NODE_PYTHON (default python3), FRAMES (training benchmark frames, 32),
# REPEAT (3), REF_STEPS and REF_WARMUP (the PyTorch reference's timed and untimed steps, 6 and
# 4), PL_FRAMES (pseudolabel frames, 1000), LOSS_TOLERANCE (relative, 0.02).
set -euo pipefail
cd "$(dirname "$0")"
DEVICE=cuda
if [ "${1:-}" = --device ]; then DEVICE=$2; fi
PY=${GHLOG_NODE_PYTHON:-python3}
FRAMES=${FRAMES:-32}
REPEAT=${REPEAT:-3}
REF_STEPS=${REF_STEPS:-6}
REF_WARMUP=${REF_WARMUP:-4}
PL_FRAMES=${PL_FRAMES:-1000}
LOSS_TOLERANCE=${LOSS_TOLERANCE:-0.02}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
started=$SECONDS
step() { echo "+ $* ($((SECONDS - started)) s)"; }

# The node's libtorch, which the trainer is linked against at run time (it was built against the
# same version: torch-version), and its onnxruntime library.
read -r torch_version torch_lib < <("$PY" -c 'import os, torch; print(torch.__version__, os.path.join(os.path.dirname(torch.__file__), "lib"))')
built=$(cat torch-version)
echo "node: $(uname -m), $(nproc) cores, torch $torch_version ($torch_lib); the trainer was built against libtorch $built"
if [ "${torch_version%%+*}" != "${built%%+*}" ]; then
  echo "error: the node's torch is $torch_version but the bundle's trainer was built against libtorch $built: build the bundle on a machine whose scripts/setup.sh installs torch ${torch_version%%+*}" >&2
  exit 1
fi
export LD_LIBRARY_PATH=$torch_lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}
ort_lib=$("$PY" -c 'import glob, os, onnxruntime; print(sorted(glob.glob(os.path.join(os.path.dirname(onnxruntime.__file__), "capi", "libonnxruntime.so*")))[0])' 2>/dev/null || true)
if [ -n "$ort_lib" ]; then
  export ORT_DYLIB_PATH=$ort_lib
  echo "onnxruntime: $ort_lib ($("$PY" -c 'import onnxruntime; print(onnxruntime.__version__, onnxruntime.get_available_providers())'))"
else
  echo "onnxruntime: not in the node's Python; the pseudolabel figures are left out"
fi
command -v nvidia-smi >/dev/null && nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv
"$PY" -c 'import torch; print("torch sees:", torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no CUDA device")'

# 1. The same short training on the CPU and on the device, from the same seed.
train() {
  bin/ghlog train data/ds -o "$work/$1" --device "$2" --seed 0 --rounds 1 --epochs 2 \
    --scale 0.5 --input 256x128 --batch 8 --no-flip -q
  test -s "$work/$1/target.onnx" || { echo "error: no target.onnx from the $2 run" >&2; exit 1; }
}
step "ghlog train data/ds --device cpu, then --device $DEVICE (seed 0, 2 epochs)"
train train-cpu cpu
train train-device "$DEVICE"
"$PY" - "$work/train-cpu/train.json" "$work/train-device/train.json" "$LOSS_TOLERANCE" <<'PY'
import json, math, sys
cpu, dev = (json.load(open(p))["history"] for p in sys.argv[1:3])
tol = float(sys.argv[3])
for a, b in zip(cpu, dev):
    rel = abs(a["loss"] - b["loss"]) / max(abs(a["loss"]), 1e-12)
    print(f"epoch {a['epoch']}: loss {a['loss']:.6f} on the CPU, {b['loss']:.6f} on the device "
          f"(relative difference {rel:.2e}); {b['images'] / b['seconds']:.1f} images/s on the device")
    assert math.isfinite(b["loss"]), b
    assert rel <= tol, f"the losses differ by {rel:.3e} > {tol}"
PY
if [ -n "$ort_lib" ]; then
  step "ghlog segment with the device run's target.onnx"
  bin/ghlog segment data/logs/greenhouse_ros2_jpeg.mcap --model "$work/train-device/target.onnx" \
    -o "$work/seg.mcap" -q
  test -s "$work/seg.mcap"
fi

# 2. The training benchmark on the device: ghlog's step against the node's PyTorch.
step "training benchmark on $DEVICE"
bench=(--bin bin --python "$PY" --device "$DEVICE" --frames "$FRAMES" --repeat "$REPEAT"
  --ref-steps "$REF_STEPS" --ref-warmup "$REF_WARMUP")
if [ -d edgenets ]; then bench+=(--edgenets edgenets); else echo "(no authors' model code in the bundle: ghlog alone)"; fi
"$PY" bench/train_bench.py "${bench[@]}"
if [ -d edgenets ] && [ "$DEVICE" != cpu ]; then
  for amp in "" "--amp bf16"; do
    # shellcheck disable=SC2086
    "$PY" bench/torch_train_reference.py --edgenets edgenets --device "$DEVICE" --steps 10 --warmup 4 $amp --json \
      | tail -1 | "$PY" -c "import json, sys; r = json.load(sys.stdin); print(f'PyTorch reference step${amp:+ with $amp}: {r[\"ms_per_image\"]:.2f} ms/image')"
  done
fi

# 3. Pseudolabel on the node's CPU cores (ONNX Runtime's CPU build: its CUDA build does not fit in
# the bundle), against the pure inference loop on the same cores.
if [ -n "$ort_lib" ]; then
  models=models/models.json
  [ -f "$models" ] || models=data/logs/models/models.json
  step "ghlog pseudolabel, $PL_FRAMES frames of 640x480, models $models, on the node's CPU"
  bin/ghlog-fixtures --out "$work/pl" --frames "$PL_FRAMES" --width 640 --height 480 --encoding jpeg >/dev/null
  bin/ghlog pseudolabel "$work/pl/greenhouse_ros2_jpeg.mcap" --models "$models" -o "$work/pl.mcap" -q --json > "$work/pl.json"
  "$PY" bench/pure_ort_loop.py "$models" --setup global-spin --frames "$((PL_FRAMES < 60 ? PL_FRAMES : 60))" > "$work/pure.json"
  "$PY" - "$work/pl.json" "$work/pure.json" "$PL_FRAMES" <<'PY'
import json, sys
r, pure, frames = json.load(open(sys.argv[1])), json.load(open(sys.argv[2])), int(sys.argv[3])
print(f"ghlog pseudolabel: {frames / r['elapsed_s']:.2f} frames/s whole run, "
      f"{r['steady_frames_per_s']:.2f} once running; pure inference loop {pure['fps']:.2f} frames/s; "
      f"ghlog once running = {100 * r['steady_frames_per_s'] / pure['fps']:.1f}% of it")
PY
fi
echo "device check done in $((SECONDS - started)) s"
