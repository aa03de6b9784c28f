#!/usr/bin/env bash
# Hybrid pick-place from scratch with the defaults, then 100 evaluation episodes of the
# mean action; prints one markdown row for docs/results/pick-place.md.
#
#   scripts/pick-place-defaults.sh [RUN_ID] [RUN_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
id=${1:-pp-defaults}
dir=${2:-runs}
armada=${ARMADA:-target/release/armada}
[ -x "$armada" ] || cargo build --release
start=$(date +%s)
"$armada" --task pick-place --run-dir "$dir" --run-id "$id" --metrics-addr "" train
minutes=$(awk -v s="$(( $(date +%s) - start ))" 'BEGIN { printf "%.1f", s / 60 }')
json=$("$armada" --task pick-place --run-dir "$dir" --metrics-addr "" eval \
  --checkpoint "$dir/$id/checkpoints" --episodes 100 --out "$dir/$id-eval" --no-pictures --json)
echo "$json"
success=$(echo "$json" | python3 -c 'import json,sys; m=json.load(sys.stdin); print(round(m["success_rate"]))')
echo "| $(date +%F) ($(git rev-parse --short HEAD)) | scripts/pick-place-defaults.sh | none | ${minutes} min | $(wc -l < "$dir/$id/episodes.jsonl") episodes | **${success}/100** |"
