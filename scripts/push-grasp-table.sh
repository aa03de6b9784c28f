#!/usr/bin/env bash
# Push-grasp with the defaults (`armada train`, skipped when the run already has a
# checkpoint), then the three test sets for the checkpoint and the baselines
# (`armada eval --suite`): random 10-block clutter, every arrangement of
# scenarios/push-grasp/ (perturbed per run), 10 novel blocks. Two evaluation
# processes share the cores: the network's policies and the baselines.
#
#   scripts/push-grasp-table.sh RUN_ID [RUNS] [SEED] [RUN_DIR]
#
# SETS adds configuration overrides to training and evaluation alike, e.g.
# SETS="--set sim.push-grasp.mask_face_max_angle_deg=0" (a row with a non-default
# configuration); ARMADA names the binary (default target/release/armada).
#
# Writes RUN_DIR/RUN_ID-suite-{net,baselines}/report.md and prints both tables.
set -euo pipefail
cd "$(dirname "$0")/.."
id=${1:?usage: scripts/push-grasp-table.sh RUN_ID [RUNS] [SEED] [RUN_DIR]}
runs=${2:-30}
seed=${3:-11}
dir=${4:-runs}
armada=${ARMADA:-target/release/armada}
read -r -a sets <<< "${SETS:-}"
[ -x "$armada" ] || cargo build --release
if [ ! -d "$dir/$id/checkpoints" ]; then
  start=$(date +%s)
  "$armada" --run-dir "$dir" --run-id "$id" --metrics-addr "" "${sets[@]}" train
  awk -v s="$(( $(date +%s) - start ))" 'BEGIN { printf "training: %.1f min\n", s / 60 }'
fi
suite() { # OUT POLICIES
  "$armada" --metrics-addr "" --seed "$seed" "${sets[@]}" eval --suite --suite-policies "$2" \
    --checkpoint "$dir/$id/checkpoints" --runs "$runs" --no-pictures --out "$1" > "$1.log" 2>&1
}
suite "$dir/$id-suite-net" learned,grasp-only &
net=$!
suite "$dir/$id-suite-baselines" heuristic,masked-grasp
wait "$net"
cat "$dir/$id-suite-net/report.md" "$dir/$id-suite-baselines/report.md"
