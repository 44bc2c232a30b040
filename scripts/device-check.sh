#!/usr/bin/env bash
# The GPU check (docs/benchmarks.md, "GPU").
#
#   bash scripts/device-check.sh --bundle DIR   # here (set up): the offline bundle for a GPU node
#   bash DIR/run.sh                             # on the GPU node (scripts/device-node.sh)
#   bash scripts/device-check.sh --dry-run      # here, in CI: the bundle builds and fits, and its
#                                               # script passes on the CPU
#   bash scripts/device-check.sh                # on a set-up machine with a GPU and network
#
# The bundle (at most 60 MiB) is what a bare GPU node needs, one with no network, no Rust
# toolchain, only the site's Python with PyTorch: ghlog's executables built here (x86-64,
# stripped), the trainer linked at run time to the node's own libtorch and CUDA libraries (it is
# built against the libtorch that scripts/setup.sh installs, so the node's torch must be that
# version: run.sh checks), a generated log and its pseudo-label dataset, the source models as
# ONNX when models/real (or GHLOG_MODELS) has them, the benchmark scripts, and the authors' model code for the
# PyTorch reference step when EDGENETS names a checkout of ShigemichiMatsuzaki/EdgeNets (MIT).
#
# On a set-up machine with a GPU (scripts/setup.sh: libtorch with its CUDA libraries in .torch/)
# the plain run
# 1. prints the GPU, trains briefly on `--device cuda` (a generated log's pseudo-labels, two
#    epochs, checked end to end: the ONNX model exists and its report has a finite loss), then
#    runs the training benchmark on the GPU: ghlog's libtorch engine against the PyTorch
#    reference step side by side when EDGENETS names a checkout of ShigemichiMatsuzaki/EdgeNets;
# 2. installs ONNX Runtime's GPU build (the `onnxruntime-gpu` wheel, the CPU wheel's version)
#    into .ort-gpu/, builds ghlog and the pure inference loop with `--features cuda`, labels a
#    generated 1000-frame 640x480 log with the real models (scripts/import-real-models.sh) on
#    the CPU and on the GPU, and prints frames/s of ghlog (whole run and once running) and of
#    the pure GPU inference loop, and the share of label pixels the GPU run gives as the CPU
#    run does (bench/label_agreement.py; it fails below 99.9%).
#
# Environment: EDGENETS (the PyTorch reference's model code), FRAMES (default 32), REPEAT
# (default 3), DEVICE (default cuda), PL_FRAMES (the pseudolabel log, default 1000), PARTS
# (default "train pseudolabel").
set -euo pipefail
cd "$(dirname "$0")/.."
DRY=0
BUNDLE=
case "${1:-}" in
  --dry-run) DRY=1 ;;
  --bundle) BUNDLE=${2:?usage: scripts/device-check.sh --bundle DIR} ;;
  "") ;;
  *) echo "usage: scripts/device-check.sh [--bundle DIR | --dry-run]" >&2; exit 2 ;;
esac
DEVICE=${DEVICE:-cuda}
FRAMES=${FRAMES:-32}
REPEAT=${REPEAT:-3}
PL_FRAMES=${PL_FRAMES:-1000}
PARTS=${PARTS:-train pseudolabel}
BIN=target/release
ORT_VERSION=1.32.0
ORT_GPU_LIB=.ort-gpu/onnxruntime/capi/libonnxruntime.so.$ORT_VERSION
BUNDLE_MAX_MIB=60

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

# The offline bundle: everything `run.sh` needs on a bare GPU node, checked to fit.
make_bundle() {
  local dir=$1
  if [ -e "$dir" ] && [ -n "$(ls -A "$dir" 2>/dev/null)" ]; then
    echo "device-check: $dir exists and is not empty" >&2
    exit 1
  fi
  mkdir -p "$dir/bin" "$dir/bench" "$dir/data"
  for exe in ghlog-torch-train ghlog-fixtures; do
    strip -o "$dir/bin/$exe" "$BIN/$exe"
  done
  # A bare node has no FFmpeg libraries: the bundle's ghlog is built without video decoding
  # (the cargo feature `video`), then the checkout's own build is put back (from cargo's cache).
  cargo build --release --quiet -p ghlog --no-default-features
  strip -o "$dir/bin/ghlog" "$BIN/ghlog"
  cargo build --release --quiet --workspace
  sed -n "s/^__version__ = '\(.*\)'/\1/p" .torch/torch/version.py > "$dir/torch-version"
  cp bench/train_bench.py bench/torch_train_reference.py bench/pure_ort_loop.py "$dir/bench/"
  cp scripts/device-node.sh "$dir/run.sh"
  if [ -n "${EDGENETS:-}" ]; then
    mkdir -p "$dir/edgenets"
    (cd "$EDGENETS" && tar cf - --exclude=.git --exclude='*.pth' --exclude='*.pt' .) | tar xf - -C "$dir/edgenets"
  fi
  local models=${GHLOG_MODELS:-models/real}
  if [ -f "$models/models.json" ]; then
    mkdir -p "$dir/models"
    cp "$models/models.json" "$models"/*.onnx "$dir/models/"
  fi
  "$BIN/ghlog-fixtures" --out "$dir/data/logs" --frames 16 --width 320 --height 240 --encoding jpeg >/dev/null
  "$BIN/ghlog" pseudolabel "$dir/data/logs/greenhouse_ros2_jpeg.mcap" --models "$dir/data/logs/models/models.json" \
    -o "$work/bundle-pseudo.mcap" --export "$dir/data/ds" -q
  local bytes
  bytes=$(du -sb "$dir" | cut -f1)
  echo "device-check: bundle $dir: $((bytes / 1024 / 1024)) MiB ($bytes bytes; at most $BUNDLE_MAX_MIB MiB), torch $(cat "$dir/torch-version")$([ -d "$dir/edgenets" ] || echo ', without the authors'"'"' model code (EDGENETS)')$([ -d "$dir/models" ] || echo ", without the real models ($models)")"
  if [ "$bytes" -gt $((BUNDLE_MAX_MIB * 1024 * 1024)) ]; then
    echo "device-check: the bundle is over $BUNDLE_MAX_MIB MiB" >&2
    exit 1
  fi
}
if [ -n "$BUNDLE" ]; then
  make_bundle "$BUNDLE"
  echo "device-check: on the GPU node: bash $BUNDLE/run.sh"
  exit 0
fi
need bench/label_agreement.py "the checkout"
need scripts/import-real-models.sh "the checkout"
plan=(
  "$BIN/ghlog-fixtures --out $work/logs --frames 16 --width 640 --height 480 --encoding jpeg"
  "$BIN/ghlog pseudolabel $work/logs/greenhouse_ros2_jpeg.mcap --models $work/logs/models/models.json -o $work/p.mcap --export $work/ds"
  "$BIN/ghlog train $work/ds -o $work/train --device $DEVICE --rounds 1 --epochs 2 --batch 8"
  ".venv/bin/python bench/train_bench.py --device $DEVICE --frames $FRAMES --repeat $REPEAT ${EDGENETS:+--edgenets $EDGENETS}"
)
# The CUDA libraries ONNX Runtime's provider loads (cuDNN, cuBLAS, cuFFT, ...): those of the
# torch wheel in .torch/ (CUDA 12), unless LD_LIBRARY_PATH already has them.
cuda_libs=$(ls -d "$PWD"/.torch/nvidia/*/lib 2>/dev/null | paste -sd: -)
gpu_env="ORT_DYLIB_PATH=$PWD/$ORT_GPU_LIB LD_LIBRARY_PATH=${cuda_libs}${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
pl_log=$work/gpu/greenhouse_ros2_jpeg.mcap
pl_plan=(
  "[ -e $ORT_GPU_LIB ] || .venv/bin/uv pip install --quiet --python .venv/bin/python --no-deps --target .ort-gpu onnxruntime-gpu==$ORT_VERSION"
  "cargo build --release -p ghlog --features cuda"
  "cargo build --release -p ghlog-pseudolabel --example infer_loop --features ghlog-infer/cuda"
  "[ -e models/real/models.json ] || bash scripts/import-real-models.sh ${GHLOG_WEIGHTS:-WEIGHTS}"
  "$BIN/ghlog-fixtures --out $work/gpu --frames $PL_FRAMES --width 640 --height 480 --encoding jpeg"
  "$BIN/ghlog pseudolabel $pl_log --models models/real/models.json -o $work/cpu.mcap -q --json > $work/cpu.json"
  "env $gpu_env $BIN/ghlog pseudolabel $pl_log --models models/real/models.json -o $work/gpu.mcap --device cuda -q --json > $work/gpu.json"
  "env $gpu_env $BIN/examples/infer_loop models/real/models.json $PL_FRAMES 1 0 cuda > $work/pure.json"
  ".venv/bin/python bench/label_agreement.py $work/cpu.mcap $work/gpu.mcap --min 0.999 > $work/agreement.json"
)
if [ "$DRY" = 1 ]; then
  # The bundle builds and fits, and its script passes here on the CPU, with this checkout's
  # Python and torch standing in for the node's.
  make_bundle "$work/bundle"
  # The rehearsal checks that every step runs, not its figures: one timed PyTorch step.
  GHLOG_NODE_PYTHON=$PWD/.venv/bin/python PYTHONPATH=$PWD/.torch:$PWD/.ort FRAMES=${FRAMES_DRY:-4} REPEAT=1 \
    REF_STEPS=1 REF_WARMUP=1 \
    PL_FRAMES=${PL_FRAMES_DRY:-8} bash "$work/bundle/run.sh" --device cpu
  echo "device-check (dry run): on a set-up GPU machine it runs:"
  printf '  %s\n' "${plan[@]}" "${pl_plan[@]}"
  # A build without the CUDA provider says so for `pseudolabel --device cuda`, never a silent
  # CPU run (the log: any generated one; the models are not opened before the device check).
  dry=$(mktemp -d)
  "$BIN/ghlog-fixtures" --out "$dry" --frames 2 --width 64 --height 48 >/dev/null
  set +e
  msg=$("$BIN/ghlog" pseudolabel "$dry/greenhouse_ros2_jpeg.mcap" --models "$dry/models/models.json" -o "$dry/cuda.mcap" --device cuda 2>&1)
  rc=$?
  set -e
  echo "  ghlog pseudolabel --device cuda here: exit $rc: $(echo "$msg" | tail -1)"
  if [ "$rc" = 0 ] && ! command -v nvidia-smi >/dev/null; then
    echo "device-check: pseudolabel --device cuda ran on a machine without a GPU" >&2
    exit 1
  fi
  rm -rf "$dry"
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
if [[ " $PARTS " == *" train "* ]]; then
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
fi

if [[ " $PARTS " == *" pseudolabel "* ]]; then
for step in "${pl_plan[@]}"; do
  echo "+ $step"
  bash -c "$step"
done
python3 - "$work" "$PL_FRAMES" <<'PY'
import json, sys
work, frames = sys.argv[1], int(sys.argv[2])
cpu, gpu = (json.load(open(f"{work}/{k}.json")) for k in ("cpu", "gpu"))
pure = json.load(open(f"{work}/pure.json"))
agree = json.load(open(f"{work}/agreement.json"))
for name, r in (("CPU", cpu), ("GPU", gpu)):
    print(f"ghlog pseudolabel on the {name}: {frames / r['elapsed_s']:.2f} frames/s whole run, "
          f"{r['steady_frames_per_s']:.2f} once running ({r['elapsed_s']:.1f} s for {frames} frames)")
print(f"pure GPU inference loop: {pure['fps']:.2f} frames/s; ghlog once running = "
      f"{100 * gpu['steady_frames_per_s'] / pure['fps']:.1f}% of it")
print(f"labels: {100 * agree['agreement']:.4f}% of {agree['pixels']} pixels as on the CPU")
PY
fi
