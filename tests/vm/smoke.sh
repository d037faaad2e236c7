#!/usr/bin/env bash
# Smoke test of the VM harness: builds the static probe, boots the VM, runs tests/vm/smoke-guest.sh
# (candump -l beside cansend, cangen and the probe on vcan0; iceoryx2; timers) and checks on the
# host that the candump log holds every frame sent, in order, with the right content.
#
# Usage: tests/vm/smoke.sh [--probe-frames N] [--cangen-frames N] [--timeout S] [--no-probe]
#   --no-probe: can-utils only (no cargo build: ~2.5 min less on a cold cache)
# Output: target/vm/out/smoke-guest/ (candump.log, probe-*.txt, guest.log, console.log, summary.txt)
set -euo pipefail
. "$(dirname "${BASH_SOURCE[0]}")/lib.sh"

probe_frames=10000 cangen_frames=500 run_timeout=300 with_probe=1
while [ $# -gt 0 ]; do
    case "$1" in
        --probe-frames) probe_frames="${2:?}"; shift 2 ;;
        --cangen-frames) cangen_frames="${2:?}"; shift 2 ;;
        --timeout) run_timeout="${2:?}"; shift 2 ;;
        --no-probe) with_probe=0; shift ;;
        -h | --help) sed -n '2,8p' "$0"; exit 0 ;;
        *) die "unknown argument '$1' (see --help)" ;;
    esac
done
for v in "$probe_frames" "$cangen_frames" "$run_timeout"; do
    [[ "$v" =~ ^[0-9]+$ ]] || die "expected a whole number, got '$v'"
done
[ "$with_probe" -eq 1 ] || probe_frames=0

t_start="$(now_s)"
bin_dir="$VM_WORK/bin/smoke"
rm -rf "$bin_dir"
mkdir -p "$bin_dir"
if [ "$with_probe" -eq 1 ]; then
    need_cmd cargo
    log "building the static probe (tests/vm/probe)"
    (
        cd "$VM_HARNESS_DIR/probe"
        # --target keeps RUSTFLAGS (static linking) away from build scripts and proc macros.
        RUSTFLAGS="-C target-feature=+crt-static" CARGO_TARGET_DIR="$VM_WORK/cargo" \
            timeout --foreground 1200 cargo build --release --locked --target x86_64-unknown-linux-gnu -q
    ) || die "building tests/vm/probe failed"
    install -m 0755 "$VM_WORK/cargo/x86_64-unknown-linux-gnu/release/spoolbench-vm-probe" "$bin_dir/"
fi
t_built="$(now_s)"

out="$VM_WORK/out/smoke-guest"
"$VM_HARNESS_DIR/run.sh" --script "$VM_HARNESS_DIR/smoke-guest.sh" --bin "$bin_dir" --out "$out" \
    --timeout "$run_timeout" --env "PROBE_FRAMES=$probe_frames" --env "CANGEN_FRAMES=$cangen_frames" \
    --env "WITH_PROBE=$with_probe"
t_vm="$(now_s)"

# --- host-side checks of what came back ----------------------------------------------------------
fail() {
    echo "[vm] ERROR: smoke check failed: $*" >&2
    exit 1
}
dump="$out/candump.log"
[ -s "$dump" ] || fail "no candump log came back ($dump)"

# candump -l lines: "(seconds.micros) vcan0 ID#HEXDATA"
bad="$(grep -cvE '^\([0-9]+\.[0-9]{6}\) vcan0 [0-9A-F]{3,8}#[0-9A-F]*$' "$dump" || true)"
[ "$bad" -eq 0 ] || fail "$bad malformed lines in $dump"

[ "$(grep -c ' vcan0 7FF#DEADBEEF00112233$' "$dump")" -eq 1 ] || fail "cansend 7FF frame not exactly once"
[ "$(grep -c ' vcan0 12345678#CAFE$' "$dump")" -eq 1 ] || fail "cansend extended frame 12345678#CAFE not exactly once"

# cangen -I 200 -L 8 -D i: fixed id, 8 bytes holding the frame counter as a little-endian integer.
# le32 VAR N: VAR = N as 4 little-endian hex bytes (printf -v: no subshell per frame).
lo="" hi=""
le32() { printf -v "$1" '%02X%02X%02X%02X' $(($2 & 255)) $((($2 >> 8) & 255)) $((($2 >> 16) & 255)) $((($2 >> 24) & 255)); }
n=0
while read -r _ _ frame; do
    le32 lo "$n"
    expected="${lo}00000000"
    [ "${frame#*#}" = "$expected" ] || fail "cangen frame $n: data ${frame#*#}, expected $expected"
    n=$((n + 1))
done < <(grep ' vcan0 200#' "$dump")
[ "$n" -eq "$cangen_frames" ] || fail "cangen: $n frames of id 200 in the capture, sent $cangen_frames"

# Probe frames: id 123, bytes 0-3 = seq (little endian), bytes 4-7 = seq ^ 0xA5A5A5A5, in order.
seq=0
while read -r _ _ frame; do
    le32 lo "$seq"
    le32 hi $((seq ^ 0xA5A5A5A5))
    expected="$lo$hi"
    [ "${frame#*#}" = "$expected" ] || fail "probe frame $seq: data ${frame#*#}, expected $expected"
    seq=$((seq + 1))
done < <(grep ' vcan0 123#' "$dump")
[ "$seq" -eq "$probe_frames" ] || fail "probe: $seq frames of id 123 in the capture, sent $probe_frames"

! grep -q DROPCOUNT "$out/guest.log" || fail "candump reported dropped frames: $(grep DROPCOUNT "$out/guest.log" | tail -n1)"
total="$(wc -l <"$dump")"
[ "$total" -eq $((2 + cangen_frames + probe_frames)) ] ||
    fail "capture has $total frames, expected $((2 + cangen_frames + probe_frames))"

if [ "$with_probe" -eq 1 ]; then
    grep -q '^PROBE can .*frames='"$probe_frames" "$out/probe-can.txt" || fail "probe can did not report"
    grep -q '^PROBE ipc-local ' "$out/probe-ipc-local.txt" || fail "probe ipc-local did not report"
    grep -q '^PROBE ipc-sub .*in_order=true' "$out/probe-ipc-sub.txt" || fail "iceoryx2 cross-process check did not report"
    grep -q '^PROBE timing ' "$out/probe-timing.txt" || fail "probe timing did not report"
fi
t_end="$(now_s)"

{
    echo "kernel: $(grep '^kernel_package=' "$VM_WORK/image/current/info" | cut -d= -f2)"
    cat "$out/vm-timing.txt"
    echo "candump frames: $total (2 cansend + $cangen_frames cangen + $probe_frames probe), all checked"
    [ "$with_probe" -eq 0 ] || grep -h '^PROBE' "$out"/probe-*.txt
    echo "probe build: $(elapsed "$t_start" "$t_built") s, VM run: $(elapsed "$t_built" "$t_vm") s, checks: $(elapsed "$t_vm" "$t_end") s"
} | tee "$out/summary.txt"
log "smoke test passed"
