#!/usr/bin/env bash
# Runs a command in a private network namespace that has only the loopback interface, up, with
# multicast on and 224.0.0.0/4 routed to it: DDS (ROS 2) and LSL discovery work between the
# processes inside and reach nothing outside. Sets SEMG_PRIVATE_NET=1 for the tests that need it.
# As root: `unshare -n`; otherwise a user namespace maps the caller to root in it (`unshare -rn`).
set -euo pipefail
if [ "$(id -u)" = "0" ]; then flags=(-n); else flags=(-r -n); fi
if ! unshare "${flags[@]}" true 2>/dev/null; then
    echo "tests/netns.sh: cannot create a network namespace (unshare ${flags[*]}); the DDS and LSL tests need one" >&2
    exit 1
fi
exec unshare "${flags[@]}" bash -c '
    set -e
    ip link set lo up
    ip link set lo multicast on
    ip route add 224.0.0.0/4 dev lo
    export SEMG_PRIVATE_NET=1
    exec "$@"
' netns "$@"
