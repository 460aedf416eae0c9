#!/usr/bin/env bash
# A two-host lab on one machine: two network namespaces joined by a veth pair, so that a
# topology's hosts really talk over a network (own addresses, own routes, a link that can be
# cut). Needs root (ip netns).
#
#   deploy/lab.sh create NAME [SUBNET]   namespaces NAME-a (SUBNET.1) and NAME-b (SUBNET.2),
#                                        default SUBNET 10.77.0
#   deploy/lab.sh link NAME up|down      bring the link between them up or down
#   deploy/lab.sh destroy NAME           remove both namespaces (and the link)
#   deploy/lab.sh demo                   run topology/mass_spring_lab.yaml across a lab, with
#                                        certificates made for it, then clean up
#
# Commands run inside a namespace with: ip netns exec NAME-a runtime up FILE --host robot
set -euo pipefail

die() { echo "lab.sh: $*" >&2; exit 1; }
[ "$(id -u)" = 0 ] || die "needs root (ip netns)"
command -v ip >/dev/null || die "needs the ip command (iproute2)"

create() {
    local name=$1 subnet=${2:-10.77.0}
    [ ${#name} -le 11 ] || die "name '$name' is longer than 11 characters (interface names)"
    ip netns add "$name-a"
    ip netns add "$name-b"
    ip link add "$name-va" type veth peer name "$name-vb"
    ip link set "$name-va" netns "$name-a"
    ip link set "$name-vb" netns "$name-b"
    ip -n "$name-a" addr add "$subnet.1/24" dev "$name-va"
    ip -n "$name-b" addr add "$subnet.2/24" dev "$name-vb"
    for side in a b; do
        ip -n "$name-$side" link set lo up
        ip -n "$name-$side" link set "$name-v$side" up
    done
    echo "lab $name: $name-a at $subnet.1, $name-b at $subnet.2"
}

link() {
    local name=$1 state=$2
    case $state in up|down) ;; *) die "link state must be up or down, not '$state'" ;; esac
    ip -n "$name-a" link set "$name-va" "$state"
}

destroy() {
    local name=$1
    ip netns del "$name-a" 2>/dev/null || true
    ip netns del "$name-b" 2>/dev/null || true
}

demo() {
    local root bin work
    root=$(cd "$(dirname "$0")/.." && pwd)
    cargo build --release --manifest-path "$root/Cargo.toml" -p runtime-cli
    bin="$root/target/release/runtime"
    work=$(mktemp -d)
    trap 'destroy rtdemo; rm -rf "$work"' EXIT
    create rtdemo 10.77.0
    "$bin" certs --out "$work/certs" --topology "$root/topology/mass_spring_lab.yaml"
    ip netns exec rtdemo-b "$bin" up "$root/topology/mass_spring_lab.yaml" --host lab \
        --certs "$work/certs" &
    ip netns exec rtdemo-a "$bin" up "$root/topology/mass_spring_lab.yaml" --host robot \
        --certs "$work/certs"
    wait
}

case ${1:-} in
    create) shift; [ $# -ge 1 ] || die "usage: lab.sh create NAME [SUBNET]"; create "$@" ;;
    link) shift; [ $# -eq 2 ] || die "usage: lab.sh link NAME up|down"; link "$@" ;;
    destroy) shift; [ $# -eq 1 ] || die "usage: lab.sh destroy NAME"; destroy "$@" ;;
    demo) demo ;;
    *) die "usage: lab.sh create|link|destroy|demo (see the top of this file)" ;;
esac
