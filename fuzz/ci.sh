#!/usr/bin/env bash
# CI's bounded fuzzing: builds every cargo-fuzz target of the workspace once and runs each for
# FUZZ_SECONDS (default 20) from the committed seeds (seeds/<target>/); a crash, a panic or a
# leak fails the run (libFuzzer exits non-zero; the input is left in artifacts/<target>/).
#
# The toolchain is stable: RUSTC_BOOTSTRAP=1 lets it take cargo-fuzz's nightly flags. The build
# is `-O --sanitizer none` (the targets are safe Rust: AddressSanitizer finds nothing a panic
# does not, and costs build and run time) with 16 codegen units (cargo-fuzz's default of 1 makes
# the large daemon crate a long serial compile).
#
# Usage: fuzz/ci.sh [TARGET...]   (default: every target)
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"   # fuzz/: cargo-fuzz's own workspace, seeds/, artifacts/

seconds="${FUZZ_SECONDS:-20}"
export RUSTC_BOOTSTRAP=1
build_flags=(-O --sanitizer none --codegen-units 16)
# FUZZ_TARGET_DIR: build elsewhere than ./target (e.g. to time a cold build)
[ -z "${FUZZ_TARGET_DIR:-}" ] || build_flags+=(--target-dir "$FUZZ_TARGET_DIR")

if ! command -v cargo-fuzz >/dev/null 2>&1; then
    cargo install cargo-fuzz --locked
fi

targets=("$@")
if [ "${#targets[@]}" -eq 0 ]; then
    mapfile -t targets < <(cargo fuzz list)
fi

t0=$(date +%s)
# the build's own output is kept, so that a failure ends with its cause (the compiler's error, or
# the disk) and not only with cargo-fuzz's backtrace
mkdir -p "${FUZZ_TARGET_DIR:-target}"
build_log="${FUZZ_TARGET_DIR:-target}/ci-build.log"
if ! cargo fuzz build "${build_flags[@]}" > "$build_log" 2>&1; then
    echo "fuzz/ci.sh: cargo fuzz build failed; its last lines:" >&2
    grep -v '^ *\(Compiling\|Downloaded\|Downloading\)' "$build_log" | tail -n 60 >&2
    echo "fuzz/ci.sh: its error lines:" >&2
    grep -E '^(error|warning: unused)|No space|Killed|signal: 9' "$build_log" | head -n 40 >&2 || true
    echo "fuzz/ci.sh: disk at the failure:" >&2
    df -h . >&2 || true
    exit 1
fi
echo "fuzz build: $(( $(date +%s) - t0 )) s"

# new inputs go to a scratch corpus, so the committed seeds stay as they are
scratch="${FUZZ_TARGET_DIR:-target}/ci-corpus"
for t in "${targets[@]}"; do
    [ -d "seeds/$t" ] || { echo "fuzz/ci.sh: no seeds/$t" >&2; exit 1; }
    mkdir -p "$scratch/$t" "artifacts/$t"
    t1=$(date +%s)
    cargo fuzz run "${build_flags[@]}" "$t" "$scratch/$t" "seeds/$t" -- \
        -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
        2> "$scratch/$t.log" || {
        tail -n 60 "$scratch/$t.log" >&2
        echo "fuzz target $t FAILED: input in fuzz/artifacts/$t/" >&2
        exit 1
    }
    runs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$scratch/$t.log" | grep -o '[0-9]*$' || echo "?")
    echo "fuzz $t: $runs inputs in $(( $(date +%s) - t1 )) s, no finding"
done
echo "fuzzing: $(( $(date +%s) - t0 )) s in all"
