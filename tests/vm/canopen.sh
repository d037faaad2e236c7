#!/usr/bin/env bash
# Interoperability with a CANopen stack nobody of this project wrote, on a real vcan0: python
# `canopen` (PyPI) as the master of spoolbench-plant-emulator --profile cia408 inside the test VM
# (tests/vm/canopen-guest.sh, the host's python through run.sh --host-root), then on the host
# tests/vm/checks/check_canopen.py decodes the candump capture with the EDS's mapping and compares
# it with what the master saw and sent (checks/test_check_canopen.py then shows that damaged copies
# of the capture fail those checks).
#
# Usage: tests/vm/canopen.sh [--no-build] [--rate HZ] [--node N] [--timeout S] [--nice N]
#   --no-build  use target/release/spoolbench-plant-emulator as it is (no cargo call)
#   defaults: 100 Hz (0x1006 = 10000 us), node 32, python timeouts 2 s (SDO, boot-up, TPDO: TCG is
#   slow), qemu at niceness -10 (0 if refused), one guest CPU, plant RK4 step 5e-5 s
# Output: target/vm/out/canopen/ (candump.log, master.json, master.log, emulator.log,
#   emulator-stats.json, checks.txt, summary.txt)
# Exit status: 0 all checks passed; 1 a check failed; run.sh's statuses for the VM part.
set -euo pipefail
. "$(dirname "${BASH_SOURCE[0]}")/lib.sh"

build=1 rate=100 node=32 timeout_s=2 nice_n=-10 run_timeout=240
while [ $# -gt 0 ]; do
    case "$1" in
        --no-build) build=0; shift ;;
        --rate) rate="${2:?}"; shift 2 ;;
        --node) node="${2:?}"; shift 2 ;;
        --timeout) timeout_s="${2:?}"; shift 2 ;;
        --nice) nice_n="${2:?}"; shift 2 ;;
        -h | --help) sed -n '2,/^set /{/^set /d;p}' "$0"; exit 0 ;;
        *) die "unknown argument '$1' (see --help)" ;;
    esac
done
need_cmd python3 objcopy ldd
host_python="$(python3 -c 'import sys; print(sys.executable)')"
"$host_python" -c 'import canopen, can' 2>/dev/null ||
    die "python modules missing: python3 -m pip install canopen (python-can comes with it)"

need_checkout_outside_tmpfs

t_start="$(now_s)"
cargo_dir="${CARGO_TARGET_DIR:-$REPO_ROOT/target}"
rel="$cargo_dir/release"
[ "$build" -eq 0 ] || build_release_bins "$cargo_dir"
emu="$rel/spoolbench-plant-emulator"
[ -x "$emu" ] || die "$emu missing (run without --no-build)"
bin_dir="$VM_WORK/bin/canopen"
rm -rf "$bin_dir"
mkdir -p "$bin_dir/lib"
objcopy --strip-debug "$emu" "$bin_dir/spoolbench-plant-emulator" || die "objcopy --strip-debug $emu failed"
while read -r lib; do
    case "$(basename "$lib")" in libc.so.* | ld-linux*) ;; *) cp -L "$lib" "$bin_dir/lib/" ;; esac
done < <(ldd "$emu" | awk '$2 == "=>" && $3 ~ /^\// { print $3 }')
t_built="$(now_s)"

out="$VM_WORK/out/canopen"
"$VM_HARNESS_DIR/run.sh" --script "$VM_HARNESS_DIR/canopen-guest.sh" --bin "$bin_dir" --out "$out" \
    --host-root --timeout "$run_timeout" --nice "$nice_n" --smp 1 \
    --env "REPO=$REPO_ROOT" --env "HOST_PYTHON=$host_python" --env "NODE=$node" --env "RATE_HZ=$rate" \
    --env "PLANT_STEP_S=5e-5" --env "TIMEOUT_S=$timeout_s"
t_vm="$(now_s)"
! grep -q DROPCOUNT "$out/guest.log" ||
    die "candump reported dropped frames: $(grep DROPCOUNT "$out/guest.log" | tail -n1)"
status=0
"$host_python" "$VM_HARNESS_DIR/checks/check_canopen.py" "$out" --eds "$REPO_ROOT/canopen/eds/cia408_valve.eds" \
    --node "$node" | tee "$out/checks.txt" || status=1
# the checks must be able to fail: damaged copies of the capture are rejected
if [ "$status" -eq 0 ] &&
    ! "$host_python" "$VM_HARNESS_DIR/checks/test_check_canopen.py" "$out" \
        --eds "$REPO_ROOT/canopen/eds/cia408_valve.eds" --node "$node" | tee "$out/checks-selftest.txt"; then
    status=1
fi
t_end="$(now_s)"
{
    grep -E '^(PASS|FAIL)' "$out/master.log" | sed 's/^/master (VM): /'
    grep -E '^python master:' "$out/guest.log" || true
    cat "$out/vm-timing.txt"
    echo "build: $(elapsed "$t_start" "$t_built") s, VM run: $(elapsed "$t_built" "$t_vm") s, checks: $(elapsed "$t_vm" "$t_end") s"
} | tee "$out/summary.txt"
[ "$status" -eq 0 ] || DIE_STATUS=1 die "CANopen interop checks failed (see $out/checks.txt)"
log "python-canopen against the emulator in the VM passed"
