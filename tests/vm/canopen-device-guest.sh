# Guest half of tests/vm/canopen-device.sh (busybox sh -eu -o pipefail, cwd /out): python-canopen,
# the host's python chrooted (`vm-host run`), as a CiA 408 valve (checks/canopen_device.py, a
# LocalNode from our EDS) on vcan0, our daemon ([device] profile = "cia408") and the core it
# starts as its master, candump -l beside them. Two runs through the daemon's API: "plain", then
# "fault" (the device raises an internal fault at SYNC FAULT_AT_SYNC of its second run); then both
# spools as two valves: a second python device at node NODE + 1, the daemon restarted on a bench
# of two axes (hp: node NODE, lp: node NODE + 1), and the run "two" naming both axes; then both
# spools on one CiA 401 I/O module (the same script as a LocalNode from cia401_io.eds, node
# MODULE_NODE, a channel pair per spool) and the run "module".
# shellcheck shell=sh
# Environment (set by canopen-device.sh): REPO (the repository's path on the host = in the
# chroot), HOST_PYTHON, NODE, MODULE_NODE, RATE_HZ, DURATION_S, FAULT_DURATION_S, FAULT_AT_SYNC.
# Leaves in /out: candump.log, device.json, device.log, daemon.log, bench.toml, plain.mcap,
# plain-status.json, plain-start.json, fault.mcap, fault-status.json, fault-start.json, and for
# the two valves device2.json, device2.log, daemon2.log, bench2.toml, two.mcap, two-status.json,
# two-start.json, and for the module module.json, module.log, daemon3.log, bench3.toml,
# module.mcap, module-status.json, module-start.json; exit-status.txt (device=N daemon=N
# daemon2=N device2=N daemon3=N module=N).

API=127.0.0.1:7878

fail() {
    echo "CANOPEN-DEVICE-GUEST ERROR: $*"
    [ ! -f /tmp/daemon.log ] || { echo "--- daemon.log (tail)"; tail -n 40 /tmp/daemon.log; }
    [ ! -f device.log ] || { echo "--- device.log"; cat device.log; }
    exit 1
}

# api_token, http: the control API's client, staged by run.sh (as bench-guest.sh's)
. /guest/api.sh

# stop PID NAME: SIGTERM, up to 20 s, then SIGKILL; NAME=STATUS into exit-status.txt.
stop() {
    kill -TERM "$1" 2>/dev/null || true
    i=0
    while kill -0 "$1" 2>/dev/null && [ "$i" -lt 200 ]; do
        i=$((i + 1))
        sleep 0.1
    done
    if kill -0 "$1" 2>/dev/null; then
        kill -KILL "$1" 2>/dev/null || true
        echo "$2=killed" >>exit-status.txt
    fi
    st=0
    wait "$1" || st=$?
    echo "$2=$st" >>exit-status.txt
}

# run NAME DURATION_S [JSON]: one run through the API (JSON: more fields of its body), its MCAP
# and last status kept in /out.
run() {
    body="{\"case\":3,\"controller\":\"C3\",\"rate_hz\":$RATE_HZ,\"delay_periods\":1,\"duration_s\":$2,\"name\":\"$1\"${3:+,$3}}"
    echo "== $1: POST /runs $body (uptime $(cut -d' ' -f1 /proc/uptime))"
    http POST /runs "$body" >"$1-start.json" || { cat "$1-start.json"; fail "$1: POST /runs refused"; }
    # the run's cycles plus the bring-up (NMT reset, boot-up, ~20 SDO transfers of 7-45 ms)
    limit=$(( ${2%.*} + 90 ))
    i=0
    until (http GET /status) >"$1-status.json" 2>/dev/null &&
        grep -q "\"last_result\":{\"name\":\"$1\"" "$1-status.json"; do
        i=$((i + 1))
        kill -0 "$daemon" 2>/dev/null || fail "$1: the daemon died during the run"
        [ "$i" -lt $((limit * 4)) ] || fail "$1: no result within $limit s ($(cat "$1-status.json"))"
        sleep 0.25
    done
    echo "== $1: ended (uptime $(cut -d' ' -f1 /proc/uptime)): $(cat "$1-status.json")"
    cp "/tmp/runs/$1.mcap" "/out/$1.mcap" || fail "$1: the daemon left no /tmp/runs/$1.mcap"
}

export NO_COLOR=1 RUST_LOG="${RUST_LOG:-info}"
[ ! -d "$VM_BIN/lib" ] || export LD_LIBRARY_PATH="$VM_BIN/lib"
# python-canopen's heartbeat producer is python-can's periodic send: the broadcast manager
grep -q '^can_bcm ' /proc/modules || fail "the can_bcm module is not loaded"
[ -x "/host$HOST_PYTHON" ] || fail "no host python at $HOST_PYTHON under /host (run.sh --host-root)"
: >exit-status.txt
mkdir -p /tmp/runs

# The master's timeouts for a device that answers an SDO in 7-45 ms under TCG and starts in
# seconds (daemon/src/device_settings.rs); the device does not watch its RPDO event timer, the
# value is written and read back all the same.
cat >bench.toml <<EOF
bench_id = "vm-pydevice"
transport = "socketcan:vcan0"
log_dir = "/tmp/runs"
api = "$API"
bridge_priority = 70

[core]
priority = 80

[supervision]
# the core's first start under TCG on a busy host took more than the default 10 s
start_timeout_ms = 30000

[device]
profile = "cia408"
node_id = $NODE
boot_timeout_ms = 5000
sdo_timeout_ms = 2000
heartbeat_ms = 100
heartbeat_timeout_ms = 1000
master_heartbeat_ms = 100
master_heartbeat_timeout_ms = 1000
rpdo_timeout_ms = 1000
EOF

# the second valve's bench: the same [device], two axes (slot i = node NODE + i)
{
    cat bench.toml
    printf '\n[[axes]]\nname = "hp"\nslot = 0\n\n[[axes]]\nname = "lp"\nslot = 1\n'
} | sed 's/^bench_id = .*/bench_id = "vm-pydevice2"/' >bench2.toml
# the module's: the same axes and timeouts, profile cia401 (slot i = channel pair i + 1)
sed -e 's/^bench_id = .*/bench_id = "vm-pymodule"/' -e 's/^profile = "cia408"/profile = "cia401"/' \
    -e "s/^node_id = .*/node_id = $MODULE_NODE/" bench2.toml >bench3.toml

# device NODE EDS LOG OUT [ARGS...]: a python device (EDS under canopen/eds/) started, up once its
# power-on boot-up is on the bus (python's start takes seconds under TCG); its pid in $dev_pid.
device() {
    node=$1 eds=$2 dlog=$3 dout=$4
    shift 4
    t0="$(cut -d' ' -f1 /proc/uptime)"
    vm-host run "$HOST_PYTHON" "$REPO/tests/vm/checks/canopen_device.py" --channel vcan0 --node "$node" \
        --eds "$REPO/canopen/eds/$eds" --out "/tmp/out/$dout" "$@" >"$dlog" 2>&1 &
    dev_pid=$!
    i=0
    until grep -q "node $node up" "$dlog" 2>/dev/null; do
        i=$((i + 1))
        kill -0 "$dev_pid" 2>/dev/null || fail "the python device (node $node) exited at start"
        [ "$i" -lt 600 ] || fail "the python device (node $node) did not start within 60 s"
        sleep 0.1
    done
    echo "== python device (node $node) up after $(awk -v a="$t0" -v b="$(cut -d' ' -f1 /proc/uptime)" 'BEGIN { printf "%.1f", b - a }') s"
}

# daemon CONFIG LOG: the daemon started, up once its API answers; its pid in $daemon.
daemon() {
    spoolbench-daemon --config "$1" 2>"$2" &
    daemon=$!
    i=0
    # in a subshell: before the daemon listens nc exits at once and the write into its FIFO
    # raises SIGPIPE, which would end this shell (seen, status 141)
    until (http GET /status) >/dev/null 2>&1; do
        i=$((i + 1))
        kill -0 "$daemon" 2>/dev/null || fail "the daemon exited before its API answered"
        [ "$i" -lt 300 ] || fail "the daemon's API did not answer within 30 s"
        sleep 0.1
    done
}

vm-candump start vcan0 /out/candump.log
device "$NODE" cia408_valve.eds device.log device.json --fault-at-sync "$FAULT_AT_SYNC" --fault-run 2
dev=$dev_pid
daemon bench.toml /tmp/daemon.log
rc=0
(run plain "$DURATION_S" && run fault "$FAULT_DURATION_S") || rc=$?
stop "$daemon" daemon
if [ "$rc" -eq 0 ]; then
    device "$((NODE + 1))" cia408_valve.eds device2.log device2.json
    dev2=$dev_pid
    daemon bench2.toml /tmp/daemon2.log
    run two "$DURATION_S" '"axes":[{"name":"hp","case":3},{"name":"lp","case":2}]' || rc=$?
    stop "$daemon" daemon2
    cp /tmp/daemon2.log /out/daemon2.log
fi
if [ "$rc" -eq 0 ]; then
    # the valves stay on the bus (pre-operational, counting the SYNCs they ignore)
    device "$MODULE_NODE" cia401_io.eds module.log module.json --profile cia401
    mod=$dev_pid
    daemon bench3.toml /tmp/daemon3.log
    run module "$DURATION_S" '"axes":[{"name":"hp","case":3},{"name":"lp","case":2}]' || rc=$?
    stop "$daemon" daemon3
    stop "$mod" module
    cp /tmp/daemon3.log /out/daemon3.log
fi
[ -z "${dev2:-}" ] || stop "$dev2" device2
stop "$dev" device
vm-candump stop vcan0
cp /tmp/daemon.log /out/daemon.log
cat device.log
[ ! -f device2.log ] || cat device2.log
[ ! -f module.log ] || cat module.log
echo "exit statuses: $(tr '\n' ' ' <exit-status.txt)"
[ "$rc" -eq 0 ] || fail "a run failed (see above)"
