#!/usr/bin/env bash
# A picture of a pseudo-label MCAP in the rerun viewer, taken headless:
#   bash scripts/rerun-screenshot.sh LOG.pseudo.mcap OUT.png [TOPIC ...]
# converts the log with `rerun mcap convert` (rerun-sdk of requirements-viewer.txt, installed by
# scripts/setup.sh into .venv-rerunsdk), keeps only the entities of the given topics (default:
# the first camera's `pseudolabel/color` overlay) and the log's text topics, and saves what
# the viewer draws at 1280x720 with the software Vulkan renderer. Needs Mesa's Vulkan driver
# (Debian: `apt-get install mesa-vulkan-drivers`); no display, no GPU.
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -ge 2 ] || { sed -n 2,8p "$0"; exit 2; }
log=$1 out=$2
shift 2
rerun=.venv-rerunsdk/bin/rerun
[ -x "$rerun" ] || { echo "no $rerun: run scripts/setup.sh --tools" >&2; exit 1; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# The viewer's state (analytics settings, caches) stays in the scratch directory.
export XDG_CONFIG_HOME=$work XDG_DATA_HOME=$work XDG_CACHE_HOME=$work
"$rerun" analytics disable >/dev/null 2>&1 || true
"$rerun" mcap convert "$log" -o "$work/all.rrd" 2>/dev/null
"$rerun" rrd print "$work/all.rrd" >"$work/chunks.txt" 2>/dev/null
entities=$(sed -n 's/.* - \(\/[^ ]*\) - data columns: .*/\1/p' "$work/chunks.txt" | sort -u)
# Text topics (status lines) stay: they show the log's own context beside the labels.
texts=$(sed -n 's/.* - \(\/[^ ]*\) - data columns: \[TextDocument.*/\1/p' "$work/chunks.txt" | sort -u)
if [ $# -eq 0 ]; then
  keep=$(grep -m1 '/pseudolabel/color$' <<<"$entities" || true)
  [ -n "$keep" ] || { echo "$log has no pseudolabel/color topic" >&2; exit 1; }
  set -- "$keep"
fi
drop=()
while read -r e; do
  wanted=0
  for t in "$@"; do [ "$e" = "$t" ] && wanted=1; done
  grep -qx -- "$e" <<<"$texts" && wanted=1
  [ $wanted = 1 ] || drop+=(--drop-entity "$e")
done <<<"$entities"
"$rerun" rrd filter "${drop[@]}" "$work/all.rrd" -o "$work/shown.rrd" 2>/dev/null
"$rerun" "$work/shown.rrd" --headless --renderer vulkan --window-size 1280x720 \
  --screenshot-to "$out" >"$work/viewer.log" 2>&1 || { cat "$work/viewer.log" >&2; exit 1; }
[ -s "$out" ] || { cat "$work/viewer.log" >&2; exit 1; }
echo "$out: $* as the rerun viewer shows it"
