#!/usr/bin/env bash
# Build an n-host LAN on one machine from network namespaces, for testing the multi-host path.
#
#   sudo deploy/netns-lan.sh up 5      # namespaces rfloc-emu, rfloc-r1..rfloc-r5 (+ rfloc-lan)
#   sudo ip netns exec rfloc-r3 <command>
#   sudo deploy/netns-lan.sh down      # remove everything it made
#
# The bridge lives in its own namespace (rfloc-lan), so nothing is added to the host's own
# network. Addresses: emulator 10.77.0.1, robot N 10.77.0.(N+1), /24, inside the namespaces only.
set -euo pipefail
PREFIX=${RFLOC_NETNS_PREFIX:-rfloc}
SUBNET=${RFLOC_NETNS_SUBNET:-10.77.0}

up() {
  local n=$1
  ip netns add "$PREFIX-lan"
  ip -n "$PREFIX-lan" link add br0 type bridge
  ip -n "$PREFIX-lan" link set br0 up
  ip -n "$PREFIX-lan" link set lo up
  local hosts=("emu") i
  for ((i = 1; i <= n; i++)); do hosts+=("r$i"); done
  local k=1
  for h in "${hosts[@]}"; do
    local ns="$PREFIX-$h"
    ip netns add "$ns"
    ip link add "v$PREFIX$h" type veth peer name "b$PREFIX$h"
    ip link set "v$PREFIX$h" netns "$ns"
    ip link set "b$PREFIX$h" netns "$PREFIX-lan"
    ip -n "$PREFIX-lan" link set "b$PREFIX$h" master br0 up
    ip -n "$ns" link set "v$PREFIX$h" name eth0
    ip -n "$ns" addr add "$SUBNET.$k/24" dev eth0
    ip -n "$ns" link set eth0 up
    ip -n "$ns" link set lo up
    k=$((k + 1))
  done
  echo "up: $PREFIX-emu at $SUBNET.1, robots $PREFIX-r1..$PREFIX-r$n at $SUBNET.2..$SUBNET.$((n + 1))"
}

down() {
  local ns
  for ns in $(ip netns list | awk '{print $1}' | grep "^$PREFIX-" || true); do
    ip netns pids "$ns" 2>/dev/null | xargs -r kill 2>/dev/null || true
    ip netns del "$ns"
  done
  echo "down: removed the $PREFIX-* namespaces"
}

case "${1:-}" in
  up) up "${2:?usage: $0 up N}" ;;
  down) down ;;
  *) echo "usage: $0 up N | down" >&2; exit 2 ;;
esac
