#!/usr/bin/env bash
# Interoperability the other way round: python `canopen` (PyPI) as the CiA 408 DEVICE
# (tests/vm/checks/canopen_device.py: a canopen.LocalNode from our shipped EDS plus its NMT,
# PDOs, state machine and a first-order spool) with our daemon + core as the master
# ([device] profile = "cia408") on a real vcan0 inside the test VM (tests/vm/canopen-device-guest.sh,
# the host's python through run.sh --host-root): a plain run and a run in which the device faults.
# Then both spools as two valves: a second python device at node N + 1 and the daemon on a bench
# of two axes, one run under one SYNC (the run "two"); then both spools on python canopen as a CiA
# 401 I/O module (node 40, a channel pair per spool, the run "module").
# Then on the host tests/vm/checks/check_canopen_device.py checks the MCAP logs (SDO transcript
# read back equal and as the device saw it, device events, /control against the TPDOs, cycles
# counted) and decodes the candump capture with the EDS mapping; checks/test_check_canopen_device.py
# then shows that damaged copies fail those checks.
#
# Usage: tests/vm/canopen-device.sh [--no-build] [--rate HZ] [--duration S] [--node N] [--nice N]
#   --no-build  use target/release's daemon, core and spoolbench as they are (no cargo call)
#   defaults: 2 Hz (at 10 Hz the Python device under TCG on a busy host answered SYNCs 15-160 ms
#   late and fell behind), plain run 8 s, fault run 4 s (the device faults at its SYNC 3), node
#   32, qemu at niceness -10 (0 if refused), one guest CPU
# Output: target/vm/out/canopen-device/ (candump.log, device.json, plain.mcap, fault.mcap, ...,
#   checks.txt, summary.txt)
# Exit status: 0 all checks passed; 1 a check failed; run.sh's statuses for the VM part.
set -euo pipefail
. "$(dirname "${BASH_SOURCE[0]}")/lib.sh"

build=1 rate=2 duration=8 fault_duration=4 fault_at_sync=3 node=32 module_node=40 nice_n=-10 run_timeout=540
while [ $# -gt 0 ]; do
    case "$1" in
        --no-build) build=0; shift ;;
        --rate) rate="${2:?}"; shift 2 ;;
        --duration) duration="${2:?}"; shift 2 ;;
        --node) node="${2:?}"; shift 2 ;;
        --nice) nice_n="${2:?}"; shift 2 ;;
        -h | --help) sed -n '2,/^set /{/^set /d;p}' "$0"; exit 0 ;;
        *) die "unknown argument '$1' (see --help)" ;;
    esac
done
need_cmd python3 objcopy ldd
host_python="$(python3 -c 'import sys; print(sys.executable)')"
"$host_python" -c 'import canopen, can, cantools, mcap, mcap_ros2' 2>/dev/null ||
    die "python modules missing: python3 -m pip install canopen cantools mcap mcap-ros2-support"
need_checkout_outside_tmpfs

t_start="$(now_s)"
cargo_dir="${CARGO_TARGET_DIR:-$REPO_ROOT/target}"
rel="$cargo_dir/release"
[ "$build" -eq 0 ] || build_release_bins "$cargo_dir"
bin_dir="$VM_WORK/bin/canopen-device"
rm -rf "$bin_dir"
mkdir -p "$bin_dir/lib"
for b in spoolbench-daemon spoolbench-core; do
    [ -x "$rel/$b" ] || die "$rel/$b missing (run without --no-build)"
    objcopy --strip-debug "$rel/$b" "$bin_dir/$b" || die "objcopy --strip-debug $rel/$b failed"
    while read -r lib; do
        case "$(basename "$lib")" in libc.so.* | ld-linux*) ;; *) cp -L "$lib" "$bin_dir/lib/" ;; esac
    done < <(ldd "$rel/$b" | awk '$2 == "=>" && $3 ~ /^\// { print $3 }')
done
[ -x "$rel/spoolbench" ] || die "$rel/spoolbench missing (run without --no-build)"
t_built="$(now_s)"

out="$VM_WORK/out/canopen-device"
"$VM_HARNESS_DIR/run.sh" --script "$VM_HARNESS_DIR/canopen-device-guest.sh" --bin "$bin_dir" --out "$out" \
    --host-root --timeout "$run_timeout" --nice "$nice_n" --smp 1 \
    --env "REPO=$REPO_ROOT" --env "HOST_PYTHON=$host_python" --env "NODE=$node" --env "MODULE_NODE=$module_node" --env "RATE_HZ=$rate" \
    --env "DURATION_S=$duration" --env "FAULT_DURATION_S=$fault_duration" --env "FAULT_AT_SYNC=$fault_at_sync"
t_vm="$(now_s)"
! grep -q DROPCOUNT "$out/guest.log" ||
    die "candump reported dropped frames: $(grep DROPCOUNT "$out/guest.log" | tail -n1)"
status=0
"$host_python" "$VM_HARNESS_DIR/checks/check_canopen_device.py" "$out" --eds "$REPO_ROOT/canopen/eds/cia408_valve.eds" \
    --node "$node" --module-node "$module_node" --module-eds "$REPO_ROOT/canopen/eds/cia401_io.eds" \
    --spoolbench "$rel/spoolbench" --rate "$rate" --fault-at-sync "$fault_at_sync" | tee "$out/checks.txt" || status=1
# the checks must be able to fail: damaged copies are rejected
if [ "$status" -eq 0 ] &&
    ! "$host_python" "$VM_HARNESS_DIR/checks/test_check_canopen_device.py" "$out" --eds "$REPO_ROOT/canopen/eds/cia408_valve.eds" \
        --node "$node" --module-node "$module_node" --module-eds "$REPO_ROOT/canopen/eds/cia401_io.eds" \
        --spoolbench "$rel/spoolbench" --rate "$rate" --fault-at-sync "$fault_at_sync" | tee "$out/checks-selftest.txt"; then
    status=1
fi
t_end="$(now_s)"
{
    grep -E '^(NOTE|FAIL)' "$out/checks.txt" || true
    grep -E '^python device:' "$out/guest.log" || true
    cat "$out/vm-timing.txt"
    echo "build: $(elapsed "$t_start" "$t_built") s, VM run: $(elapsed "$t_built" "$t_vm") s, checks: $(elapsed "$t_vm" "$t_end") s"
} | tee "$out/summary.txt"
[ "$status" -eq 0 ] || DIE_STATUS=1 die "python-canopen device checks failed (see $out/checks.txt)"
log "our master against python-canopen's device in the VM passed"
