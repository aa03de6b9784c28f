#!/usr/bin/env bash
# The learned pick-place detector end to end, as docs/results/pick-place-detector.md
# reports it: an auto-labelled dataset, the detector trained from scratch, its stereo
# test on fresh same-colour and textured scenes (beside the colour blob detector), the
# scripted expert acting on its estimates, and a hybrid SAC policy (trained on scenes
# of mixed looks with the simulator's object positions) acting on them.
#
#   scripts/pick-place-detector.sh [OUT_DIR]      (default runs/pp-detector)
#
# A stage whose output is already there (OUT_DIR/data, OUT_DIR/detector/
# detector.safetensors, OUT_DIR/sac/checkpoints) is not run again.
set -euo pipefail
out=${1:-runs/pp-detector}
armada=target/release/armada
[ -x "$armada" ] || cargo build --release
common=(--metrics-addr "")
mkdir -p "$out"
[ -d "$out/data" ] || "$armada" "${common[@]}" sim dataset --out "$out/data" --images 4000
weights="$out/detector/detector.safetensors"
[ -f "$weights" ] || "$armada" "${common[@]}" detector train --data "$out/data" --out "$out/detector" --epochs 20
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
# The hybrid SAC policy: trained with the defaults on scenes of mixed looks (the
# simulator's object positions in its state), tested on the detector's.
[ -d "$out/sac/checkpoints" ] || "$armada" "${common[@]}" --task pick-place --run-dir "$out" --run-id sac \
  --set 'sim.pick-place.appearance="mixed"' --set 'sim.pick-place.object_source="ground-truth"' train
for look in same-colour textured; do
  "$armada" "${common[@]}" --task pick-place "${det[@]}" --set "sim.pick-place.appearance=\"$look\"" \
    eval --checkpoint "$out/sac/checkpoints" --episodes 100 --out "$out/sac-$look" --no-pictures --json
done
