#!/usr/bin/env bash
# Checks that the VM harness fails loudly: a failing guest script, a hanging one and a VM whose
# init cannot start must each give run.sh's documented non-zero status and an "[vm] ERROR" line,
# and a script's files must come back even when it fails.
#
# Usage: tests/vm/selftest.sh        (about 1 minute)
set -euo pipefail
. "$(dirname "${BASH_SOURCE[0]}")/lib.sh"

tmp="$(mktemp -d "${TMPDIR:-/tmp}/vm-selftest.XXXXXX")"
trap 'rm -rf "$tmp"' EXIT

# expect STATUS NAME -- run.sh ARGS: runs the harness, checks its exit status and error line.
expect() {
    local want="$1" name="$2"
    shift 3
    local got=0
    log "selftest: $name (expect status $want)"
    "$VM_HARNESS_DIR/run.sh" "$@" >"$tmp/$name.log" 2>&1 || got=$?
    if [ "$got" -ne "$want" ]; then
        tail -n 20 "$tmp/$name.log" >&2
        die "selftest '$name': run.sh exited with $got, expected $want"
    fi
    if [ "$want" -ne 0 ] && ! grep -q '^\[vm\] ERROR' "$tmp/$name.log"; then
        die "selftest '$name': failed without an '[vm] ERROR' line"
    fi
    log "selftest: $name ok: $(grep '^\[vm\] ERROR' "$tmp/$name.log" || echo 'no error')"
}

cat >"$tmp/fails.sh" <<'EOF'
echo "partial result" > /out/partial.txt
test -e /sys/class/net/vcan0
exit 3
EOF
expect 3 failing-script -- --script "$tmp/fails.sh" --out "$tmp/out-fails" --timeout 120
[ "$(cat "$tmp/out-fails/partial.txt")" = "partial result" ] || die "selftest: files of a failing script did not come back"
[ "$(cat "$tmp/out-fails/guest.rc")" = 3 ] || die "selftest: guest.rc does not hold the script's status"

cat >"$tmp/hangs.sh" <<'EOF'
candump vcan0 > /dev/null &
sleep 1000
EOF
expect 124 hanging-script -- --script "$tmp/hangs.sh" --out "$tmp/out-hangs" --timeout 40

cat >"$tmp/ok.sh" <<'EOF'
echo fine
EOF
# The kernel panics when it cannot run init; panic=-1 and -no-reboot turn that into a qemu exit.
expect 125 no-init -- --script "$tmp/ok.sh" --out "$tmp/out-noinit" --timeout 60 --boot-retries 0 \
    --kernel-args "tsc=reliable rdinit=/does-not-exist init=/does-not-exist"

expect 0 passing-script -- --script "$tmp/ok.sh" --out "$tmp/out-ok" --timeout 120
grep -qx fine "$tmp/out-ok/guest.log" || die "selftest: guest.log lacks the script's output"
log "selftest passed"
