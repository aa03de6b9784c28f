#!/usr/bin/env bash
# Four test "hosts" on one Linux machine: network namespaces joined by veth pairs
# through a bridge, each link capped by a token bucket (tc tbf) in both directions.
# Needs root, iproute2 and a kernel with network namespaces, veth, bridge and tbf.
#
#   deploy/netns/hosts.sh up   [TAG] [NET] [RATE]  # namespaces TAG-a … TAG-d
#   deploy/netns/hosts.sh cut  TAG HOST           # take HOST's link down (a, b, c or d)
#   deploy/netns/hosts.sh heal TAG HOST           # bring it back
#   deploy/netns/hosts.sh loss TAG HOST PERMILLE  # drop that share of HOST's packets
#                                                 # each way (0: none), with nftables
#   deploy/netns/hosts.sh dropped TAG HOST        # packets the loss rules dropped
#   deploy/netns/hosts.sh down [TAG]              # remove namespaces, links and bridge
#
# TAG (default "arm", at most 8 characters) prefixes every name. NET (default
# 10.211.0) is a private /24 that only these hosts use: the bridge, in the calling
# namespace, is NET.1 (where a test can run relays between the hosts), host a is
# NET.10, b NET.11, c NET.12, d NET.13. RATE (default 100mbit) caps each direction of
# each host's link. Latency: this kernel family often lacks `tc netem` ("Specified
# qdisc kind is unknown"); `up` says whether it has it, and tests/tests/netns_fleet.rs
# adds latency with a delaying TCP relay on NET.1 instead. Loss uses nftables
# (`nft`, kernel nf_tables with numgen): each packet into or out of the host is dropped
# with probability PERMILLE/1000, counted.
set -euo pipefail
cmd=${1:?usage: hosts.sh up|down|cut|heal [TAG] ...}
tag=${2:-arm}
hosts=(a b c d)

die() { echo "hosts.sh: $*" >&2; exit 1; }
[ ${#tag} -le 8 ] || die "TAG must be at most 8 characters (interface names are 15)"
[ "$(id -u)" = 0 ] || die "needs root (network namespaces)"
command -v ip >/dev/null || die "needs iproute2 (ip)"
command -v tc >/dev/null || die "needs iproute2 (tc)"

up() {
  local net=${1:-10.211.0} rate=${2:-100mbit}
  ip netns add "$tag-probe" 2>/dev/null || die "cannot create a network namespace (kernel without CONFIG_NET_NS?)"
  ip netns del "$tag-probe"
  ip link add "${tag}br" type bridge || die "cannot create a bridge (kernel without CONFIG_BRIDGE?)"
  ip addr add "$net.1/24" dev "${tag}br"
  ip link set "${tag}br" up
  local i=10
  for h in "${hosts[@]}"; do
    local ns="$tag-$h" host_if="${tag}v$h" peer="${tag}p$h"
    ip netns add "$ns"
    ip link add "$host_if" type veth peer name "$peer" || die "cannot create a veth pair (CONFIG_VETH?)"
    ip link set "$peer" netns "$ns"
    ip -n "$ns" link set "$peer" name eth0
    ip -n "$ns" addr add "$net.$i/24" dev eth0
    ip -n "$ns" link set lo up
    ip -n "$ns" link set eth0 up
    ip link set "$host_if" master "${tag}br"
    ip link set "$host_if" up
    # Towards the host, and from it.
    tc qdisc add dev "$host_if" root tbf rate "$rate" burst 256kb latency 200ms \
      || die "tc tbf unavailable (CONFIG_NET_SCH_TBF?)"
    ip netns exec "$ns" tc qdisc add dev eth0 root tbf rate "$rate" burst 256kb latency 200ms
    i=$((i + 1))
  done
  if ip netns exec "$tag-a" tc qdisc add dev lo root netem delay 1ms 2>/dev/null; then
    ip netns exec "$tag-a" tc qdisc del dev lo root
    echo "netem: available"
  else
    echo "netem: unavailable (latency needs a relay)"
  fi
  echo "hosts up: $tag-a $net.10, $tag-b $net.11, $tag-c $net.12, $tag-d $net.13 (bridge $net.1, $rate each way)"
}

down() {
  for h in "${hosts[@]}"; do
    ip netns del "$tag-$h" 2>/dev/null || true
    ip link del "${tag}v$h" 2>/dev/null || true
  done
  ip link del "${tag}br" 2>/dev/null || true
}

link() {
  local h=${1:?HOST: a, b, c or d} state=$2
  ip link set "${tag}v$h" "$state"
}

loss() {
  local h=${1:?HOST: a, b, c or d} permille=${2:?PERMILLE: 0-1000}
  case "$permille" in ''|*[!0-9]*) die "PERMILLE must be a whole number 0-1000" ;; esac
  [ "$permille" -le 1000 ] || die "PERMILLE must be at most 1000"
  command -v nft >/dev/null || die "needs nftables (nft) for packet loss"
  local ns="$tag-$h"
  ip netns exec "$ns" nft delete table inet armada_loss 2>/dev/null || true
  [ "$permille" = 0 ] && return 0
  ip netns exec "$ns" nft -f - <<EOF || die "cannot add the loss rules (kernel without nf_tables or numgen?)"
table inet armada_loss {
  chain input { type filter hook input priority 0; policy accept; numgen random mod 1000 < $permille counter drop; }
  chain output { type filter hook output priority 0; policy accept; numgen random mod 1000 < $permille counter drop; }
}
EOF
}

dropped() {
  local h=${1:?HOST: a, b, c or d}
  ip netns exec "$tag-$h" nft list table inet armada_loss 2>/dev/null \
    | awk '/counter packets/ { for (i = 1; i <= NF; i++) if ($i == "packets") n += $(i + 1) } END { print n + 0 }'
}

case "$cmd" in
  up) up "${3:-}" "${4:-}" ;;
  down) down ;;
  cut) link "${3:-}" down ;;
  heal) link "${3:-}" up ;;
  loss) loss "${3:-}" "${4:-}" ;;
  dropped) dropped "${3:-}" ;;
  *) die "unknown command $cmd (up, down, cut, heal, loss, dropped)" ;;
esac
