#!/usr/bin/env bash
# The acceptance evaluations of one trained push-grasp run, greedy: random 10-block
# clutter and 10 novel blocks (30 runs each, also with --adapt) and every arrangement of
# scenarios/push-grasp/ (30 perturbed runs per file), one after the other. (`armada eval
# --suite`, in scripts/push-grasp-table.sh, puts the greedy sets and the baselines in one
# table; this adds --adapt and keeps each set's steps.jsonl in its own folder for the
# pg_mask_census example.)
#
#   scripts/push-grasp-evals.sh RUN_ID [RUN_DIR] [SEED]
#
# Writes RUN_DIR/RUN_ID-{r30,n30,r30-adapt,n30-adapt,arr30}/ (metrics.json, report.md,
# steps.jsonl) with a .log beside each; `python3 scripts/push-grasp-eval-table.py
# RUN_DIR/RUN_ID` prints their figures. ARMADA names the binary (default
# target/release/armada).
set -euo pipefail
cd "$(dirname "$0")/.."
id=${1:?usage: scripts/push-grasp-evals.sh RUN_ID [RUN_DIR] [SEED]}
dir=${2:-runs}
seed=${3:-11}
armada=${ARMADA:-target/release/armada}
ckpt="$dir/$id/checkpoints"
[ -d "$ckpt" ] || { echo "no checkpoints in $ckpt" >&2; exit 1; }
one() { # NAME ARGS...
  local name=$1
  shift
  "$armada" --metrics-addr "" --seed "$seed" eval --checkpoint "$ckpt" "$@" \
    --no-pictures --json --out "$dir/$id-$name" > "$dir/$id-$name.log" 2>&1
  echo "$id-$name done"
}
one r30 --random 10 --runs 30
one n30 --novel 10 --runs 30
one arr30 --scenario scenarios/push-grasp/*.toml --runs 30
one r30-adapt --random 10 --runs 30 --adapt
one n30-adapt --novel 10 --runs 30 --adapt
