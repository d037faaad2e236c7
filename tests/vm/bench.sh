#!/usr/bin/env bash
# The whole bench inside the VM on a real vcan0, checked on the host: builds the bench binaries
# static, boots the VM, runs tests/vm/bench-guest.sh (candump -l vcan0 beside
# spoolbench-plant-emulator, spoolbench-daemon and the spoolbench-core it starts, all on
# socketcan:vcan0; a plain run, then a short run under a foreign cangen flood) and checks what
# came back with tests/vm/checks/check_bench.py (capture = MCAP frames, cantools decoding and
# positions, metrics = offline simulation, foreign frames counted; checks/test_check_bench.py then
# shows that damaged copies of the capture fail those checks).
#
# Usage: tests/vm/bench.sh [--rate HZ] [--case N] [--controller C] [--delay D] [--duration S]
#          [--fault-duration S] [--fault-gap-ms MS] [--foreign-id HEX] [--no-fault] [--exact]
#          [--plant-step S] [--nice N] [--pin-cpus] [--smp N] [--warmup S] [--timeout S] [--no-build]
#          [--dynamic]
#   defaults: 100 Hz, case 3, C3, delay 1 period, 10 s; fault run 3 s of cangen -g 1 -I 7FF;
#   one guest CPU (--smp 1: a wake-up across two TCG vCPUs costs ~1 ms on a busy host, which
#   tripled the feedback round trip; see README); C3 because it is stable at 100 Hz with one
#   period of delay in the offline simulation (C1/C2/C1-qs are not at this rate);
#   plant RK4 step 5e-5 s (the emulator's default 5e-6 s is 10x too slow for an emulated vCPU;
#   the offline simulation of the checks uses the same step); qemu at host niceness -10 (run.sh
#   --nice: on a busy host the guest's deadlines need the vCPU threads on the CPU; 0 if refused)
#   --warmup S  an unchecked run of S s first (default 1; 0: none): qemu translates guest code on
#               its first execution, which cost the first cycles of the first run their feedback
#               (kept in target/vm/out/bench/warmup/, not checked)
#   --pin-cpus  core on guest CPU 1, daemon bridge and emulator on CPU 0
#   --exact     fail on timing too: every cycle run, no late or missed feedback, metrics equal to
#               the simulation's bit for bit (without it those are reported as NOTE lines)
#   --no-build  use the binaries already built (no cargo call)
#   --dynamic   the ordinary release build in target/release instead of the static one (shares
#               every dependency with `cargo build --release`; a cold static build alone took
#               more than 9.5 min here), debug-stripped, with libgcc_s/libm for the guest
# Output: target/vm/out/bench/ (bench/ and fault/ run dirs, checks-*.txt/json, summary.txt)
# Exit status: 0 all checks passed; 1 a check failed; run.sh's statuses (124 timeout, 125 no
# boot, 4 harness error) for the VM part.
set -euo pipefail
. "$(dirname "${BASH_SOURCE[0]}")/lib.sh"

rate=100 case_n=3 controller=C3 delay=1 duration=10 fault_duration=3 fault_gap_ms=1
foreign_id=7FF plant_step_s=5e-5 nice_n=-10 pin_cpus=0 smp=1 warmup_s=1 dynamic=0 with_fault=1 exact=0 run_timeout=300 build=1
while [ $# -gt 0 ]; do
    case "$1" in
        --rate) rate="${2:?}"; shift 2 ;;
        --case) case_n="${2:?}"; shift 2 ;;
        --controller) controller="${2:?}"; shift 2 ;;
        --delay) delay="${2:?}"; shift 2 ;;
        --duration) duration="${2:?}"; shift 2 ;;
        --fault-duration) fault_duration="${2:?}"; shift 2 ;;
        --fault-gap-ms) fault_gap_ms="${2:?}"; shift 2 ;;
        --foreign-id) foreign_id="${2:?}"; shift 2 ;;
        --plant-step) plant_step_s="${2:?}"; shift 2 ;;
        --nice) nice_n="${2:?}"; shift 2 ;;
        --pin-cpus) pin_cpus=1; shift ;;
        --smp) smp="${2:?}"; shift 2 ;;
        --warmup) warmup_s="${2:?}"; shift 2 ;;
        --no-fault) with_fault=0; shift ;;
        --exact) exact=1; shift ;;
        --timeout) run_timeout="${2:?}"; shift 2 ;;
        --no-build) build=0; shift ;;
        --dynamic) dynamic=1; shift ;;
        -h | --help) sed -n '2,/^set /{/^set /d;p}' "$0"; exit 0 ;;
        *) die "unknown argument '$1' (see --help)" ;;
    esac
done
for v in "$case_n" "$run_timeout" "$fault_gap_ms"; do
    [[ "$v" =~ ^[0-9]+$ ]] || die "expected a whole number, got '$v'"
done
for v in "$rate" "$delay" "$duration" "$fault_duration" "$warmup_s"; do
    [[ "$v" =~ ^[0-9]+(\.[0-9]+)?$ ]] || die "expected a number, got '$v'"
done
[[ "$plant_step_s" =~ ^[0-9.]+(e-?[0-9]+)?$ ]] || die "--plant-step takes a number of seconds, got '$plant_step_s'"
[[ "$foreign_id" =~ ^[0-7]?[0-9A-Fa-f]{1,2}$ ]] || die "--foreign-id takes an 11-bit hex id, got '$foreign_id'"
# The bench's own identifiers (can-protocol/README.md): a flood on one of them forges bench
# frames instead of being foreign traffic.
case "$((16#$foreign_id))" in
    128 | 385 | 513 | 641 | 1793) die "--foreign-id $foreign_id is one of the bench's identifiers" ;;
esac
need_cmd python3
python3 -c 'import cantools, mcap, mcap_ros2' 2>/dev/null ||
    die "python modules missing: python3 -m pip install cantools mcap mcap-ros2-support"

t_start="$(now_s)"
cargo_dir="$VM_WORK/cargo"
rel="$cargo_dir/x86_64-unknown-linux-gnu/release"
bins=(spoolbench-daemon spoolbench-core spoolbench-plant-emulator)
if [ "$dynamic" -eq 1 ]; then
    # The ordinary release build (target/release, shared with `cargo build --release`): no
    # second copy of every dependency. The guest gets debug-stripped copies and the shared
    # libraries ldd names that its base image lacks (it has libc and the loader).
    cargo_dir="${CARGO_TARGET_DIR:-$REPO_ROOT/target}"
    rel="$cargo_dir/release"
    [ "$build" -eq 0 ] || build_release_bins "$cargo_dir"
elif [ "$build" -eq 1 ]; then
    need_cmd cargo
    log "building the bench binaries static (target dir $cargo_dir)"
    # --target keeps RUSTFLAGS (static linking) away from build scripts and proc macros; no
    # debug info (the workspace's release profile has debug = 1): 5 MB instead of 40 MB each.
    (
        cd "$REPO_ROOT"
        RUSTFLAGS="-C target-feature=+crt-static" CARGO_PROFILE_RELEASE_DEBUG=0 CARGO_TARGET_DIR="$cargo_dir" \
            timeout --foreground 1500 cargo build --release --locked --target x86_64-unknown-linux-gnu -q \
            -p daemon -p rt-core -p plant-emulator -p cli --bins
    ) || die "building the static bench binaries failed"
fi
for b in "${bins[@]}" spoolbench; do
    [ -x "$rel/$b" ] || die "$rel/$b missing (run without --no-build)"
done
bin_dir="$VM_WORK/bin/bench"
rm -rf "$bin_dir"
mkdir -p "$bin_dir"
if [ "$dynamic" -eq 1 ]; then
    need_cmd objcopy ldd
    mkdir -p "$bin_dir/lib"
    for b in "${bins[@]}"; do
        objcopy --strip-debug "$rel/$b" "$bin_dir/$b" || die "objcopy --strip-debug $rel/$b failed"
        while read -r lib; do
            case "$(basename "$lib")" in libc.so.* | ld-linux*) ;; *) cp -L "$lib" "$bin_dir/lib/" ;; esac
        done < <(ldd "$rel/$b" | awk '$2 == "=>" && $3 ~ /^\// { print $3 }')
    done
else
    for b in "${bins[@]}"; do ln -s "$rel/$b" "$bin_dir/$b"; done
fi
t_built="$(now_s)"

runs="bench"
[ "$with_fault" -eq 0 ] || runs="bench fault"
guest_runs="$runs"
awk -v w="$warmup_s" 'BEGIN { exit !(w > 0) }' && guest_runs="warmup $runs"
out="$VM_WORK/out/bench"
"$VM_HARNESS_DIR/run.sh" --script "$VM_HARNESS_DIR/bench-guest.sh" --bin "$bin_dir" --out "$out" \
    --timeout "$run_timeout" --nice "$nice_n" --smp "$smp" --env "RATE_HZ=$rate" --env "CASE=$case_n" --env "CONTROLLER=$controller" \
    --env "DELAY=$delay" --env "DURATION_S=$duration" --env "FAULT_DURATION_S=$fault_duration" \
    --env "FAULT_GAP_MS=$fault_gap_ms" --env "FOREIGN_ID=$foreign_id" --env "PLANT_STEP_S=$plant_step_s" --env "PIN_CPUS=$pin_cpus" \
    --env "WARMUP_S=$warmup_s" --env "RUNS=$guest_runs"
t_vm="$(now_s)"

# --- host-side checks ----------------------------------------------------------------------------
! grep -q DROPCOUNT "$out/guest.log" ||
    die "candump reported dropped frames: $(grep DROPCOUNT "$out/guest.log" | tail -n1)"
status=0
exact_arg=()
[ "$exact" -eq 0 ] || exact_arg=(--exact)
for r in $runs; do
    fault_arg=()
    [ "$r" != fault ] || fault_arg=(--fault --foreign-id "$foreign_id")
    # The host runs the same static build of `spoolbench` (report, sim) as the guest's daemon.
    if ! python3 "$VM_HARNESS_DIR/checks/check_bench.py" "$out/$r" --dbc "$REPO_ROOT/can-protocol/spoolbench.dbc" \
        --spoolbench "$rel/spoolbench" --summary "$out/checks-$r.json" ${fault_arg[@]+"${fault_arg[@]}"} \
        ${exact_arg[@]+"${exact_arg[@]}"} | tee "$out/checks-$r.txt"; then
        status=1
    fi
done
# The checks must be able to fail: damaged copies of the capture are rejected.
if [ "$status" -eq 0 ] &&
    ! python3 "$VM_HARNESS_DIR/checks/test_check_bench.py" "$out/bench" --dbc "$REPO_ROOT/can-protocol/spoolbench.dbc" \
        --spoolbench "$rel/spoolbench" | tee "$out/checks-selftest.txt"; then
    status=1
fi
t_end="$(now_s)"

{
    echo "kernel: $(grep '^kernel_package=' "$VM_WORK/image/current/info" | cut -d= -f2)"
    echo "scenario: case $case_n $controller at $rate Hz, delay $delay periods, ${duration} s, plant step $plant_step_s s; fault run ${fault_duration} s of cangen -g $fault_gap_ms -I $foreign_id"
    cat "$out/vm-timing.txt"
    for r in $runs; do
        python3 - "$out/checks-$r.json" <<'EOF'
import json, sys
s = json.load(open(sys.argv[1]))
f = s["facts"]
core = f.get("core_summary") or {}
print(f"{s['run']}: {len(s['passed'])} passed, {len(s['failed'])} failed; frames capture {f.get('capture_frames')} "
      f"mcap {f.get('mcap_frames')} order {f.get('order')}; late {f.get('late_frames')} missed {f.get('missed_feedback')} "
      f"overruns {f.get('overruns')}; metrics {f.get('metrics_parity')}; foreign {f.get('foreign_frames')}; "
      f"core wake max {(core.get('wake_latency') or {}).get('max_us')} us, feedback rtt p99 {(core.get('feedback_rtt') or {}).get('p99_us')} us")
for x in s["failed"]:
    print(f"  FAILED: {x}")
EOF
    done
    echo "build: $(elapsed "$t_start" "$t_built") s, VM run: $(elapsed "$t_built" "$t_vm") s, checks: $(elapsed "$t_vm" "$t_end") s"
} | tee "$out/summary.txt"
[ "$status" -eq 0 ] || DIE_STATUS=1 die "bench checks failed (see $out/checks-*.txt)"
log "bench in the VM passed"
