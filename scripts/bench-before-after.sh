#!/usr/bin/env bash
# The same benchmarks from two builds, alternating, in the same minutes: one JSON line
# per measurement, tagged with the build ("before" or "after") and the round.
#
#   scripts/bench-before-after.sh BEFORE_BINARY AFTER_BINARY [ROUNDS] [BENCHES]
#
# e.g. build the commit before a change in a worktree (`git worktree add /tmp/before
# REV && (cd /tmp/before && cargo build --release)`), then
#   scripts/bench-before-after.sh /tmp/before/target/release/armada target/release/armada 2
# BENCHES defaults to "net sac sim replay". Run it with nothing else on the machine.
# BEFORE_ARGS and AFTER_ARGS add global flags to one build's commands (e.g.
# AFTER_ARGS="--set net.push-grasp.fine_head=no" for a like-for-like network), and
# BENCH_ARGS flags to every bench (e.g. BENCH_ARGS="--net compact").
set -euo pipefail
before=${1:?usage: scripts/bench-before-after.sh BEFORE_BINARY AFTER_BINARY [ROUNDS] [BENCHES]}
after=${2:?usage: scripts/bench-before-after.sh BEFORE_BINARY AFTER_BINARY [ROUNDS] [BENCHES]}
rounds=${3:-2}
benches=${4:-net sac sim replay}
read -r -a before_args <<< "${BEFORE_ARGS:-}"
read -r -a after_args <<< "${AFTER_ARGS:-}"
read -r -a bench_args <<< "${BENCH_ARGS:-}"
for round in $(seq 1 "$rounds"); do
  for bench in $benches; do
    for build in before after; do
      bin=$before
      extra=("${before_args[@]}")
      if [ "$build" = after ]; then
        bin=$after
        extra=("${after_args[@]}")
      fi
      "$bin" --metrics-addr "" "${extra[@]}" bench "$bench" "${bench_args[@]}" --json 2>/dev/null |
        sed "s/^{/{\"build\": \"$build\", \"round\": $round, /"
    done
  done
done
