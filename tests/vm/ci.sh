#!/usr/bin/env bash
# CI entry point of the VM stage (for .ci/run, after the apt packages in apt-packages.txt are
# installed): the VM image, the smoke test (can-utils on vcan0, candump log checked), the
# whole bench on vcan0 (tests/vm/bench.sh: static build, plain run + foreign-flood run, host
# checks), then python-canopen as the master of the emulator's CiA 408 valve
# (tests/vm/canopen.sh) and as the CiA 408 device of our daemon + core
# (tests/vm/canopen-device.sh), inside one overall time limit.
#
# Usage: tests/vm/ci.sh [--with-selftest] [--with-probe] [--no-bench] [--no-canopen] [--static]
#                       [--bench-arg ARG]...
#   --with-selftest  also the harness self-test (~1.5 min)
#   --with-probe     also the smoke test's static probe (its own cold build: ~2.5 min); the bench
#                    covers SocketCAN + tokio and iceoryx2 in the guest, so CI leaves it out
#   --no-bench       image and smoke only (and the CANopen interop unless --no-canopen)
#   --no-canopen     without the python-canopen interop runs (canopen.sh, canopen-device.sh)
#   --static         the bench's static build (bench.sh's default) instead of --dynamic, the
#                    ordinary release build that the test stage before this one has warmed: a
#                    cold static build alone took more than 9.5 min on the 2-core dev host
#   --bench-arg ARG  passed on to bench.sh (repeatable), e.g. --bench-arg --rate --bench-arg 200
#   (--skip-selftest and --no-probe, the former opt-outs, are accepted and are the default now)
#   environment: SPOOLBENCH_VM_CI_LIMIT_S (default 900: the whole stage, cold static build
#   included, must fit in 15 minutes; python canopen's start under TCG alone took ~2 min of
#   canopen-device.sh on a loaded host)
set -euo pipefail
. "$(dirname "${BASH_SOURCE[0]}")/lib.sh"

run_selftest=0 run_bench=1 run_canopen=1 with_probe=0 static=0
smoke_args=() bench_args=()
while [ $# -gt 0 ]; do
    case "$1" in
        --with-selftest) run_selftest=1; shift ;;
        --with-probe) with_probe=1; shift ;;
        --skip-selftest) run_selftest=0; shift ;;
        --no-probe) with_probe=0; shift ;;
        --no-bench) run_bench=0; shift ;;
        --no-canopen) run_canopen=0; shift ;;
        --static) static=1; shift ;;
        --bench-arg) bench_args+=("${2:?--bench-arg needs a value}"); shift 2 ;;
        *) die "unknown argument '$1' (see the header of $0)" ;;
    esac
done
[ "$with_probe" -eq 1 ] || smoke_args+=(--no-probe)
[ "$static" -eq 1 ] || bench_args=(--dynamic ${bench_args[@]+"${bench_args[@]}"})
limit_s="${SPOOLBENCH_VM_CI_LIMIT_S:-900}"
t0="$(now_s)"
deadline=$(($(date +%s) + limit_s))

# stage NAME CMD...: runs one step within what is left of the overall limit.
stage() {
    local name="$1" left
    shift
    left=$((deadline - $(date +%s)))
    [ "$left" -gt 10 ] || die "VM CI stage out of time before '$name' (limit ${limit_s}s)"
    log "ci: $name (at most ${left}s left)"
    timeout --kill-after=15 "$left" "$@" || die "VM CI stage '$name' failed (status $?)"
}

stage "build image" "$VM_HARNESS_DIR/build-image.sh" >/dev/null
[ "$run_selftest" -eq 0 ] || stage selftest "$VM_HARNESS_DIR/selftest.sh"
stage smoke "$VM_HARNESS_DIR/smoke.sh" ${smoke_args[@]+"${smoke_args[@]}"}
[ "$run_bench" -eq 0 ] || stage bench "$VM_HARNESS_DIR/bench.sh" ${bench_args[@]+"${bench_args[@]}"}
# canopen.sh builds the release plant emulator (a no-op after bench.sh --dynamic); python canopen
# comes from pip
[ "$run_canopen" -eq 0 ] || stage canopen "$VM_HARNESS_DIR/canopen.sh"
# the same release binaries (its cargo call is a no-op by then): the daemon and core as master
[ "$run_canopen" -eq 0 ] || stage canopen-device "$VM_HARNESS_DIR/canopen-device.sh"
log "ci: VM stage passed in $(elapsed "$t0" "$(now_s)") s"
