#!/usr/bin/env bash
# The board and the PC as two hosts on one machine: network namespaces ID-board (10.47.0.1/24)
# and ID-pc (10.47.0.2/24) joined by a veth pair (ID-b in the board, ID-p in the PC), loopback up
# in both. Needs root and iproute2 (ip, tc).
#
#   deploy/two-hosts.sh [-n ID] up                 create both namespaces and the link
#   deploy/two-hosts.sh [-n ID] down               remove them (whatever is left of them)
#   deploy/two-hosts.sh [-n ID] exec board|pc CMD  run CMD inside one host
#   deploy/two-hosts.sh [-n ID] shape MBIT         token-bucket (tc tbf) limit, both directions
#   deploy/two-hosts.sh [-n ID] unshape            remove the limit
#   deploy/two-hosts.sh [-n ID] cut | restore      pull / plug the cable (link down / up)
#   deploy/two-hosts.sh [-n ID] tx-bytes board|pc  bytes sent so far by that host's end of the link
#
# ID (default rgs, at most 12 characters) keeps parallel pairs apart. Example, the two profiles:
#   sudo deploy/two-hosts.sh up && sudo deploy/two-hosts.sh shape 20
#   sudo deploy/two-hosts.sh exec board deploy/board.sh --listen tcp/0.0.0.0:7447
#   sudo deploy/two-hosts.sh exec pc deploy/pc.sh --connect tcp/10.47.0.1:7447
set -euo pipefail

ID=rgs
if [[ "${1:-}" == "-n" ]]; then
  ID="${2:?-n needs an id}"
  shift 2
fi
if [[ ! "$ID" =~ ^[A-Za-z0-9]{1,12}$ ]]; then
  echo "two-hosts: id must be 1-12 letters or digits, got '$ID'" >&2
  exit 2
fi
BOARD_NS="$ID-board" PC_NS="$ID-pc" BOARD_IF="$ID-b" PC_IF="$ID-p"
BOARD_IP=10.47.0.1 PC_IP=10.47.0.2

die() { echo "two-hosts: $*" >&2; exit 2; }
ns_of() {
  case "$1" in
    board) echo "$BOARD_NS" ;;
    pc) echo "$PC_NS" ;;
    *) die "host must be board or pc, got '$1'" ;;
  esac
}
if_of() { [[ "$1" == board ]] && echo "$BOARD_IF" || echo "$PC_IF"; }
exists() { ip netns list | awk '{print $1}' | grep -qx "$1"; }

up() {
  exists "$BOARD_NS" && die "namespace $BOARD_NS exists already (down first)"
  exists "$PC_NS" && die "namespace $PC_NS exists already (down first)"
  trap 'down >/dev/null 2>&1 || true' ERR
  ip netns add "$BOARD_NS"
  ip netns add "$PC_NS"
  ip link add "$BOARD_IF" netns "$BOARD_NS" type veth peer name "$PC_IF" netns "$PC_NS"
  ip -n "$BOARD_NS" addr add "$BOARD_IP/24" dev "$BOARD_IF"
  ip -n "$PC_NS" addr add "$PC_IP/24" dev "$PC_IF"
  for side in board pc; do
    ip -n "$(ns_of $side)" link set lo up
    ip -n "$(ns_of $side)" link set "$(if_of $side)" up
  done
  trap - ERR
  echo "board $BOARD_NS $BOARD_IP ($BOARD_IF), pc $PC_NS $PC_IP ($PC_IF)"
}

down() {
  local rc=0
  for ns in "$BOARD_NS" "$PC_NS"; do
    if exists "$ns"; then
      ip netns pids "$ns" 2>/dev/null | xargs -r kill -TERM 2>/dev/null || true
      ip netns delete "$ns" || rc=1
    fi
  done
  return $rc
}

shape() {
  local mbit="${1:?shape needs a rate in Mbit/s}"
  [[ "$mbit" =~ ^[0-9]+([.][0-9]+)?$ ]] || die "rate must be a number of Mbit/s, got '$mbit'"
  for side in board pc; do
    # burst: a few full packets; latency: how long a packet may wait in the bucket's queue
    ip netns exec "$(ns_of $side)" tc qdisc replace dev "$(if_of $side)" root tbf \
      rate "${mbit}mbit" burst 32kb latency 100ms
  done
}

unshape() {
  for side in board pc; do
    ip netns exec "$(ns_of $side)" tc qdisc del dev "$(if_of $side)" root 2>/dev/null || true
  done
}

link_set() {
  for side in board pc; do
    ip -n "$(ns_of $side)" link set "$(if_of $side)" "$1"
  done
}

cmd="${1:-}"
[[ -n "$cmd" ]] && shift
case "$cmd" in
  up) up ;;
  down) down ;;
  exec)
    [[ $# -ge 2 ]] || die "usage: exec board|pc CMD..."
    ns="$(ns_of "$1")"
    shift
    exec ip netns exec "$ns" "$@"
    ;;
  shape) shape "$@" ;;
  unshape) unshape ;;
  cut) link_set down ;;
  restore) link_set up ;;
  tx-bytes)
    side="${1:?tx-bytes needs board or pc}"
    ip netns exec "$(ns_of "$side")" cat "/sys/class/net/$(if_of "$side")/statistics/tx_bytes"
    ;;
  *) die "usage: two-hosts.sh [-n ID] up|down|exec board|pc CMD...|shape MBIT|unshape|cut|restore|tx-bytes board|pc" ;;
esac
