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
set -euo pipefail
before=${1:?usage: scripts/bench-before-after.sh BEFORE_BINARY AFTER_BINARY [ROUNDS] [BENCHES]}
after=${2:?usage: scripts/bench-before-after.sh BEFORE_BINARY AFTER_BINARY [ROUNDS] [BENCHES]}
rounds=${3:-2}
benches=${4:-net sac sim replay}
for round in $(seq 1 "$rounds"); do
  for bench in $benches; do
    for build in before after; do
      bin=$before
      [ "$build" = after ] && bin=$after
      "$bin" --metrics-addr "" bench "$bench" --json 2>/dev/null |
        sed "s/^{/{\"build\": \"$build\", \"round\": $round, /"
    done
  done
done
