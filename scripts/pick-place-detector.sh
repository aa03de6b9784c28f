#!/usr/bin/env bash
# The learned pick-place detector end to end, as docs/results/pick-place-detector.md
# reports it: an auto-labelled dataset, the detector trained from scratch, its stereo
# test on fresh same-colour and textured scenes (beside the colour blob detector), and
# the scripted expert acting on its estimates.
#
#   scripts/pick-place-detector.sh [OUT_DIR]      (default runs/pp-detector)
set -euo pipefail
out=${1:-runs/pp-detector}
armada=target/release/armada
[ -x "$armada" ] || cargo build --release
common=(--metrics-addr "")
"$armada" "${common[@]}" sim dataset --out "$out/data" --images 2000
"$armada" "${common[@]}" detector train --data "$out/data" --out "$out/detector" --epochs 16
weights="$out/detector/detector.safetensors"
"$armada" "${common[@]}" detector eval --weights "$weights" --scenes 50 --json > "$out/eval.json"
"$armada" "${common[@]}" detector eval --weights "$weights" --scenes 50
det=(--set sim.pick-place.object_source=detector --set "sim.pick-place.detector_weights=\"$weights\"")
for look in same-colour textured; do
  for objects in 1 5; do
    "$armada" "${common[@]}" --task pick-place "${det[@]}" --set "sim.pick-place.appearance=\"$look\"" \
      eval --policy heuristic --mode pure --objects "$objects" --episodes 50 \
      --out "$out/expert-$look-$objects" --no-pictures --json
  done
done
