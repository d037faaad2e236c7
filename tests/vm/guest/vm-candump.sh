#!/bin/sh
# Guest helper: `vm-candump start IFACE FILE` runs `candump -l` on IFACE in the background and
# returns once it is bound (so no frame sent afterwards is missed); `vm-candump stop IFACE` stops
# it (SIGINT: candump flushes its log) and moves the log to FILE. Drop reports (candump -d,
# "DROPCOUNT: ...") go to the caller's stdout, i.e. guest.log.
set -eu
cmd="${1:?usage: vm-candump start IFACE FILE | stop IFACE}"
iface="${2:?interface missing}"
state="/run/vm-candump-$iface"

# Receivers bound on IFACE, from the CAN core's receive lists.
receivers() { grep -cE "^ +$iface +[0-9A-Fa-f]" /proc/net/can/rcvlist_all || true; }

case "$cmd" in
start)
    file="${3:?usage: vm-candump start IFACE FILE}"
    [ ! -e "$state.pid" ] || { echo "vm-candump: already running on $iface" >&2; exit 1; }
    mkdir -p "$state.d"
    before="$(receivers)"
    # A large receive buffer: under emulation candump writing its log is slower than a bursty
    # sender (init raised net.core.rmem_max for this).
    (cd "$state.d" && exec candump -l -d -r 16777216 "$iface") &
    pid=$!
    echo "$pid" > "$state.pid"
    echo "$file" > "$state.file"
    i=0
    while [ "$(receivers)" -le "$before" ]; do
        i=$((i + 1))
        kill -0 "$pid" 2>/dev/null || { echo "vm-candump: candump on $iface exited early" >&2; exit 1; }
        [ "$i" -lt 200 ] || { echo "vm-candump: candump did not bind to $iface within 20 s" >&2; exit 1; }
        sleep 0.1
    done
    ;;
stop)
    [ -e "$state.pid" ] || { echo "vm-candump: not running on $iface" >&2; exit 1; }
    pid="$(cat "$state.pid")"
    file="$(cat "$state.file")"
    kill -INT "$pid" 2>/dev/null || true
    i=0
    while kill -0 "$pid" 2>/dev/null; do
        i=$((i + 1))
        [ "$i" -lt 100 ] || { echo "vm-candump: candump on $iface ignored SIGINT for 10 s" >&2; kill -KILL "$pid"; exit 1; }
        sleep 0.1
    done
    set -- "$state.d"/candump-*.log
    [ -f "$1" ] || { echo "vm-candump: candump wrote no log for $iface" >&2; exit 1; }
    mv "$1" "$file"
    rm -rf "$state.d" "$state.pid" "$state.file"
    ;;
*)
    echo "vm-candump: unknown command '$cmd' (start|stop)" >&2
    exit 2
    ;;
esac
