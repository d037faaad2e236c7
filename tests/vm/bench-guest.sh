# Guest half of tests/vm/bench.sh (busybox sh -eu -o pipefail, cwd /out): the whole bench on vcan0.
# shellcheck shell=sh
# Per run: candump -l vcan0, spoolbench-plant-emulator and spoolbench-daemon (which starts
# spoolbench-core for the run) as separate processes on socketcan:vcan0, one scenario through the
# daemon's control API, then everything stopped in reverse order. The "bench" run is the plain
# scenario, the "fault" run the same with cangen flooding vcan0 with a foreign identifier.
# Each run leaves /out/<run>/ (written in tmpfs, copied after the run): run.mcap, candump.log, daemon.log, emulator.log,
# emulator-stats.json, status.json (GET /status at the end: last_result), start.json,
# bench.toml, plant.toml, exit-status.txt (emulator=N daemon=N, "killed" when a stop timed out).
# Environment (set by bench.sh): RATE_HZ CASE CONTROLLER DELAY DURATION_S FAULT_DURATION_S
# FAULT_GAP_MS FOREIGN_ID PLANT_STEP_S PIN_CPUS (0/1) WARMUP_S RUNS (words out of "warmup bench
# fault", run in that order).

API=127.0.0.1:7878
IFACE=vcan0
RUNS="${RUNS:-bench fault}"

step() { echo "== $* (uptime $(cut -d' ' -f1 /proc/uptime))"; }
fail() {
    echo "BENCH-GUEST ERROR: $*"
    exit 1
}

# wait_gone PID SECONDS: 0 once PID has exited, 1 if it is still there after SECONDS.
wait_gone() {
    i=0
    while kill -0 "$1" 2>/dev/null; do
        i=$((i + 1))
        [ "$i" -le $(($2 * 10)) ] || return 1
        sleep 0.1
    done
    return 0
}

# stop_proc NAME PID: SIGTERM, up to 15 s, then SIGKILL; prints NAME=STATUS into exit-status.txt.
stop_proc() {
    if ! kill -0 "$2" 2>/dev/null; then
        st=0
        wait "$2" || st=$?
        echo "$1=$st exited-early" >>exit-status.txt
        echo "$1 had already exited with status $st"
        return 0
    fi
    kill -TERM "$2" 2>/dev/null || true
    if wait_gone "$2" 15; then
        st=0
        wait "$2" || st=$?
        echo "$1=$st" >>exit-status.txt
    else
        kill -KILL "$2" 2>/dev/null || true
        wait "$2" 2>/dev/null || true
        echo "$1=killed" >>exit-status.txt
        echo "$1 ignored SIGTERM for 15 s: killed"
    fi
}

# api_token, http, http_get: the control API's client, staged by run.sh
. /guest/api.sh

# pin TEXT: TEXT when PIN_CPUS=1 (core on CPU 1; daemon bridge and emulator on CPU 0).
pin() { [ "${PIN_CPUS:-0}" -ne 1 ] || echo "$1"; }

# run_one NAME DURATION_S FLOOD(0/1)
run_one() {
    name="$1" duration="$2" flood="$3"
    # Everything is written to tmpfs and copied to /out (9p) after the run: a log line written
    # straight to 9p is a round trip to the host, and the daemon logs from its bridge thread.
    dir="/tmp/bench-out/$name"
    mkdir -p "$dir" /tmp/runs
    cd "$dir" || fail "cd $dir"
    : >exit-status.txt
    cat >bench.toml <<EOF
bench_id = "vm"
transport = "socketcan:$IFACE"
log_dir = "/tmp/runs"
api = "$API"
bridge_priority = 70
$(pin "bridge_cpu = 0")

[core]
priority = 80
$(pin "cpu = 1")

[emulator]
# started by bench-guest.sh itself (the daemon only records this in the run's metadata)
transport = "socketcan:$IFACE"
config = "plant.toml"
priority = 60
EOF
    # The RK4 step of the emulated plant: the default 5 us costs 200,000 steps per second of
    # wall clock whatever the control rate, more than an emulated vCPU has; the host checks
    # run the offline simulation with the same step (read back from the MCAP's metadata).
    cat >plant.toml <<EOF
[plant]
max_step_s = $PLANT_STEP_S
EOF

    step "$name: candump -l $IFACE"
    vm-candump start "$IFACE" "$dir/candump.log"

    emu_pin="$(pin "--cpu 0")"
    step "$name: plant emulator (rate $RATE_HZ Hz, delay $DELAY)"
    spoolbench-plant-emulator --transport "socketcan:$IFACE" --config "$dir/plant.toml" \
        --rate "$RATE_HZ" --delay "$DELAY" --priority 60 ${emu_pin:+$emu_pin} --stats "$dir/emulator-stats.json" 2>emulator.log &
    emu_pid=$!

    step "$name: daemon"
    spoolbench-daemon --config "$dir/bench.toml" 2>daemon.log &
    daemon_pid=$!
    i=0
    until http_get /status >/dev/null 2>&1; do
        i=$((i + 1))
        kill -0 "$daemon_pid" 2>/dev/null || { cat daemon.log; fail "$name: the daemon exited before its API answered"; }
        kill -0 "$emu_pid" 2>/dev/null || { cat emulator.log; fail "$name: the emulator exited early"; }
        [ "$i" -lt 300 ] || fail "$name: the daemon's API did not answer within 30 s"
        sleep 0.1
    done

    gen_pid=""
    if [ "$flood" -eq 1 ]; then
        step "$name: cangen $IFACE -g $FAULT_GAP_MS -I $FOREIGN_ID -L 8 (foreign traffic)"
        cangen "$IFACE" -g "$FAULT_GAP_MS" -I "$FOREIGN_ID" -L 8 2>cangen.log &
        gen_pid=$!
        sleep 0.5
        kill -0 "$gen_pid" 2>/dev/null || { cat cangen.log; fail "$name: cangen exited at once"; }
    fi

    step "$name: POST /runs case $CASE $CONTROLLER $RATE_HZ Hz delay $DELAY, $duration s"
    body="{\"case\":$CASE,\"controller\":\"$CONTROLLER\",\"rate_hz\":$RATE_HZ,\"delay_periods\":$DELAY,\"duration_s\":$duration,\"name\":\"$name\"}"
    http POST /runs "$body" >start.json || { cat start.json daemon.log; fail "$name: POST /runs refused ($body)"; }
    cat start.json
    echo

    # The run lasts `duration` s of wall clock (real-time loop) plus the core's start lead.
    limit=$(( ${duration%.*} + 60 ))
    i=0
    while :; do
        if http_get /status >status.json 2>/dev/null &&
            grep -q "\"last_result\":{\"name\":\"$name\"" status.json; then
            break
        fi
        i=$((i + 1))
        kill -0 "$daemon_pid" 2>/dev/null || { cat daemon.log; fail "$name: the daemon died during the run"; }
        [ "$i" -lt $((limit * 4)) ] || fail "$name: no result within ${limit} s (last status: $(cat status.json 2>/dev/null))"
        sleep 0.25
    done
    step "$name: run ended"
    cat status.json
    echo

    if [ -n "$gen_pid" ]; then
        kill -INT "$gen_pid" 2>/dev/null || true
        wait_gone "$gen_pid" 5 || kill -KILL "$gen_pid" 2>/dev/null || true
        wait "$gen_pid" 2>/dev/null || true
    fi
    stop_proc daemon "$daemon_pid"
    stop_proc emulator "$emu_pid"
    step "$name: stop candump"
    vm-candump stop "$IFACE"
    cp "/tmp/runs/$name.mcap" "$dir/run.mcap" || fail "$name: the daemon left no /tmp/runs/$name.mcap"
    echo "$name: exit statuses: $(tr '\n' ' ' <exit-status.txt)"
    echo "$name: candump $(wc -l <candump.log) frames, MCAP $(wc -c <run.mcap) bytes"
    cd /out || fail "cd /out"
    cp -r "$dir" /out/ || fail "$name: cannot copy $dir to /out"
}

# Whatever happens, what the run wrote so far comes back (the MCAP is readable when cut short).
# shellcheck disable=SC2154 # rc is assigned inside the trap
trap 'rc=$?; [ "$rc" -eq 0 ] || { mkdir -p /out/tmp-runs; cp /tmp/runs/*.mcap /out/tmp-runs/ 2>/dev/null; cp -r /tmp/bench-out/. /out/ 2>/dev/null; true; }' EXIT

export NO_COLOR=1 RUST_LOG="${RUST_LOG:-info}"
# shared libraries of a dynamically linked build (bench.sh --dynamic)
[ ! -d "$VM_BIN/lib" ] || export LD_LIBRARY_PATH="$VM_BIN/lib"
# No ASLR in this throw-away VM: qemu keys its translated code by virtual address, so with the
# binaries at the same addresses a later run reuses what an earlier one translated (seen: the
# fault run's cycle 0 got its feedback in time only like this; one sample on a busy host).
echo 0 >/proc/sys/kernel/randomize_va_space
for r in $RUNS; do
    case "$r" in
    # a short unchecked run first: qemu translates guest code on its first execution, keyed
    # by virtual address (hence no ASLR above); the first bench run's first cycles missed
    # their feedback without it
    warmup) run_one warmup "${WARMUP_S:-1}" 0 ;;
    bench) run_one bench "$DURATION_S" 0 ;;
    fault) run_one fault "$FAULT_DURATION_S" 1 ;;
    *) fail "unknown run '$r' in RUNS" ;;
    esac
done
step "done"
