#!/usr/bin/env bash
# CI entry point of the VM stage (for .ci/run, after the apt packages in apt-packages.txt are
# installed): the harness self-test, the smoke test, then the whole bench on vcan0
# (tests/vm/bench.sh: static build, plain run + foreign-flood run, host checks), inside one
# overall time limit.
#
# Usage: tests/vm/ci.sh [--skip-selftest] [--no-probe] [--no-bench] [--bench-arg ARG]...
#   --bench-arg ARG  passed on to bench.sh (repeatable), e.g. --bench-arg --rate --bench-arg 100
#   environment: SPOOLBENCH_VM_CI_LIMIT_S (default 540)
set -euo pipefail
. "$(dirname "${BASH_SOURCE[0]}")/lib.sh"

run_selftest=1 run_bench=1
smoke_args=() bench_args=()
while [ $# -gt 0 ]; do
    case "$1" in
        --skip-selftest) run_selftest=0; shift ;;
        --no-probe) smoke_args+=(--no-probe); shift ;;
        --no-bench) run_bench=0; shift ;;
        --bench-arg) bench_args+=("${2:?--bench-arg needs a value}"); shift 2 ;;
        *) die "unknown argument '$1' (see the header of $0)" ;;
    esac
done
limit_s="${SPOOLBENCH_VM_CI_LIMIT_S:-540}"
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
log "ci: VM stage passed in $(elapsed "$t0" "$(now_s)") s"
