#!/usr/bin/env bash
# One policy on the held-out arrangements of scenarios/push-grasp-holdout/ (written by
# scripts/push-grasp-holdout-scenarios.py; never used to choose a default), greedy,
# perturbed runs as for scenarios/push-grasp/.
#
#   scripts/push-grasp-holdout-evals.sh RUN_ID|heuristic|masked-grasp [RUNS] [RUN_DIR] [SEED]
#
# Writes RUN_DIR/NAME-hold/ (metrics.json, report.md, per-file steps.jsonl) and a .log
# beside it; `python3 scripts/push-grasp-eval-table.py RUN_DIR/NAME --files` prints it
# (the set "hold"). ARMADA names the binary (default target/release/armada).
set -euo pipefail
cd "$(dirname "$0")/.."
who=${1:?usage: scripts/push-grasp-holdout-evals.sh RUN_ID|heuristic|masked-grasp [RUNS] [RUN_DIR] [SEED]}
runs=${2:-30}
dir=${3:-runs}
seed=${4:-11}
armada=${ARMADA:-target/release/armada}
case "$who" in
  heuristic | masked-grasp) policy=(--policy "$who") ;;
  *)
    [ -d "$dir/$who/checkpoints" ] || { echo "no checkpoints in $dir/$who/checkpoints" >&2; exit 1; }
    policy=(--checkpoint "$dir/$who/checkpoints")
    ;;
esac
"$armada" --metrics-addr "" --seed "$seed" eval "${policy[@]}" \
  --scenario scenarios/push-grasp-holdout/*.toml --runs "$runs" \
  --no-pictures --json --out "$dir/$who-hold" > "$dir/$who-hold.log" 2>&1
echo "$who-hold done"
