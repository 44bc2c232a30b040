#!/usr/bin/env bash
# One benchmark of docs/benchmarks.md, after the set-up (and, for those that need it, the pure
# inference loop's build):
#   scripts/bench.sh NAME [ARGS...]    NAME: extract, score, pseudolabel, models, train, fleet, video
# runs `.venv/bin/python bench/NAME_bench.py ARGS...`; each script's --help gives its options.
set -euo pipefail
cd "$(dirname "$0")/.."
name=${1:-}
case "$name" in
  extract | score | pseudolabel | models | train | fleet | video) shift ;;
  *)
    echo "usage: scripts/bench.sh NAME [ARGS...]   (NAME: extract, score, pseudolabel, models, train, fleet, video)" >&2
    exit 2
    ;;
esac
bash scripts/setup.sh >/dev/null
case "$name" in
  pseudolabel | models) cargo build --release --quiet -p ghlog-pseudolabel --example infer_loop ;;
  video) cargo build --release --quiet -p ghlog-frames --example decode_video ;;
esac
script=bench/${name/models/model}_bench.py
exec .venv/bin/python "$script" "$@"
