#!/usr/bin/env bash
# Boots the test VM (qemu TCG, Debian kernel, vcan0 up) and runs one guest script inside it.
#
# Usage: tests/vm/run.sh --script FILE [--bin DIR] [--out DIR] [--timeout S] [--boot-timeout S]
#                        [--smp N] [--mem MB] [--env NAME=VALUE]...
#   --script FILE   guest script, run by busybox `sh -eu -o pipefail` as root in /out (= $VM_OUT) after the
#                   modules are loaded, vcan0 is up and tmpfs is on /dev/shm and /tmp
#   --bin DIR       files copied to the guest's /opt/spoolbench/bin (= $VM_BIN, first on PATH);
#                   use static binaries (RUSTFLAGS="-C target-feature=+crt-static")
#   --out DIR       host directory shared (9p) as the guest's /out; default target/vm/out/<script>;
#                   emptied first (only if empty, a previous output or under target/vm);
#                   holds guest.log, guest.rc, console.log and whatever the script writes
#   --timeout S     hard limit for the whole VM run, boot included (default 300)
#   --boot-timeout S  limit until the guest init reports it booted (default 60)
#   --boot-retries N  boots retried after a boot timeout (default 1)
#   --smp N / --mem MB  guest CPUs (default 2) and memory (default 2048)
#   --env NAME=VALUE  exported to the guest script (repeatable)
#   --kernel-args "..."  extra kernel command line (default: tsc=reliable, see lib.sh)
#   --nice N        host scheduling niceness of qemu (default 0; e.g. -10 for a real-time guest
#                   on a busy host; a value the host refuses is reported and 0 is used)
#   --host-root     share the host's / read-only (9p): the guest mounts it on /host and
#                   `vm-host run CMD` runs a host program (python with its pip packages) chrooted
#                   into it, on the guest's kernel and vcan0
# Exit status: the guest script's status (0 = success); 124 = timeout; 125 = VM did not boot or
# its setup failed; 4 = harness error. Every failure prints a line starting with "[vm] ERROR".
set -euo pipefail
. "$(dirname "${BASH_SOURCE[0]}")/lib.sh"

script="" bin_dir="" out_dir="" nice_n=0 run_timeout=300 boot_timeout=60 boot_retries=1 smp=2 mem=2048 host_root=0
envs=()
kernel_args="$VM_DEFAULT_KERNEL_ARGS"
while [ $# -gt 0 ]; do
    case "$1" in
        --script) script="${2:?}"; shift 2 ;;
        --bin) bin_dir="${2:?}"; shift 2 ;;
        --out) out_dir="${2:?}"; shift 2 ;;
        --timeout) run_timeout="${2:?}"; shift 2 ;;
        --boot-timeout) boot_timeout="${2:?}"; shift 2 ;;
        --boot-retries) boot_retries="${2:?}"; shift 2 ;;
        --smp) smp="${2:?}"; shift 2 ;;
        --mem) mem="${2:?}"; shift 2 ;;
        --env) envs+=("${2:?}"); shift 2 ;;
        --kernel-args) kernel_args="${2?}"; shift 2 ;;
        --nice) nice_n="${2:?}"; shift 2 ;;
        --host-root) host_root=1; shift ;;
        -h | --help) sed -n '2,28p' "$0"; exit 0 ;;
        *) die "unknown argument '$1' (see --help)" ;;
    esac
done
[ -n "$script" ] || die "--script FILE is required (see --help)"
[ -f "$script" ] || die "guest script '$script' does not exist"
[ -z "$bin_dir" ] || [ -d "$bin_dir" ] || die "--bin '$bin_dir' is not a directory"
for v in "$run_timeout" "$boot_timeout" "$boot_retries" "$smp" "$mem"; do
    [[ "$v" =~ ^[0-9]+$ ]] || die "timeouts, --smp and --mem take whole numbers, got '$v'"
done
[[ "$nice_n" =~ ^-?[0-9]+$ ]] || die "--nice takes a whole number, got '$nice_n'"
if [ "$nice_n" -ne 0 ] && ! nice -n "$nice_n" true 2>/dev/null; then
    log "the host refuses niceness $nice_n for qemu (not root?): running it at 0"
    nice_n=0
fi
for e in ${envs[@]+"${envs[@]}"}; do
    [[ "$e" =~ ^[A-Za-z_][A-Za-z0-9_]*=.*$ ]] || die "--env takes NAME=VALUE, got '$e'"
done
need_cmd qemu-system-x86_64 cpio timeout

name="$(basename "$script")"
name="${name%.*}"
out_dir="${out_dir:-$VM_WORK/out/$name}"
mkdir -p "$out_dir"
out_dir="$(cd "$out_dir" && pwd)"
# Emptied before each run, but only if it is empty, a previous run.sh output (marker file) or
# under the harness's work dir:
# a mistyped --out must not wipe a source tree.
vm_work_abs="$(mkdir -p "$VM_WORK" && cd "$VM_WORK" && pwd)"
if [ -n "$(ls -A "$out_dir")" ] && [ ! -e "$out_dir/.spoolbench-vm-out" ] &&
    [[ "$out_dir" != "$vm_work_abs"/* ]]; then
    die "refusing to empty --out $out_dir: not empty and not a previous run.sh output"
fi
find "$out_dir" -mindepth 1 -delete
touch "$out_dir/.spoolbench-vm-out"
image="$("$VM_HARNESS_DIR/build-image.sh")" || die "building the VM image failed"
run_dir="$(mktemp -d "$VM_WORK/run.XXXXXX")"
qemu_pid=""
cleanup() {
    [ -z "$qemu_pid" ] || kill "$qemu_pid" 2>/dev/null || true
    rm -rf "$run_dir"
}
trap cleanup EXIT

# Per-run overlay: the guest script, its environment and the binaries.
stage="$run_dir/stage"
mkdir -p "$stage/guest" "$stage/opt/spoolbench/bin"
cp "$script" "$stage/guest/script.sh"
# the control API's client the guest scripts source (api_token, http)
cp "$VM_HARNESS_DIR/guest-api.sh" "$stage/guest/api.sh"
: >"$stage/guest/env"
# The guest stops the script a little before the host kills the VM, so its status and files survive.
guest_limit=$((run_timeout > 40 ? run_timeout - 20 : run_timeout / 2 + 1))
echo "export VM_SCRIPT_TIMEOUT_S=$guest_limit" >>"$stage/guest/env"
for e in ${envs[@]+"${envs[@]}"}; do
    printf 'export %s=%q\n' "${e%%=*}" "${e#*=}" >>"$stage/guest/env"
done
host_root_args=()
if [ "$host_root" -eq 1 ]; then
    : >"$stage/guest/host-root"
    host_root_args=(-fsdev "local,id=hostroot,path=/,security_model=none,readonly=on"
        -device "virtio-9p-pci,fsdev=hostroot,mount_tag=hostroot")
fi
# -L: a directory of symlinks into target/ must carry the binaries, not dangling links.
[ -z "$bin_dir" ] || cp -rL --preserve=mode "$bin_dir"/. "$stage/opt/spoolbench/bin/"
make_initrd "$image/base.cpio.zst" "$stage" "$run_dir/initrd.cpio"

console="$out_dir/console.log"
t0=""
booted_at=""
# boot_vm: starts qemu in the background (pid in qemu_pid) and returns once the guest init reported
# that it booted (status 0), or after qemu died / boot_timeout passed without that (status 1).
boot_vm() {
    : >"$console"
    t0="$(now_s)"
    booted_at=""
    # TCG because KVM is not available on the CI hosts; -nodefaults so that no NIC/VGA/option ROM
    # is emulated; the guest powers off itself, -no-reboot turns a guest panic (panic=-1) into an exit.
    # nice: under TCG every guest thread is a share of qemu's vCPU threads; on a host busy with
    # other work a real-time guest only keeps its deadlines if those threads get the CPU.
    nice -n "$nice_n" timeout --foreground --kill-after=10 "$run_timeout" qemu-system-x86_64 \
        -accel tcg -cpu max -smp "$smp" -m "$mem" \
        -nodefaults -no-reboot -display none -monitor none \
        -serial "file:$console" \
        -kernel "$image/vmlinuz" -initrd "$run_dir/initrd.cpio" \
        -append "console=ttyS0 panic=-1 rdinit=/init $kernel_args" \
        -fsdev "local,id=out,path=$out_dir,security_model=none" \
        -device "virtio-9p-pci,fsdev=out,mount_tag=out" \
        ${host_root_args[@]+"${host_root_args[@]}"} \
        </dev/null >"$run_dir/qemu.stdout" 2>&1 &
    qemu_pid=$!
    # Follow the console live.
    tail -n +1 -F --pid="$qemu_pid" "$console" 2>/dev/null | sed -u 's/^/  guest| /' >&2 &
    while kill -0 "$qemu_pid" 2>/dev/null; do
        if grep -q '@@SPOOLBENCH-VM booted' "$console"; then
            booted_at="$(now_s)"
            log "guest booted after $(elapsed "$t0" "$booted_at") s"
            return 0
        fi
        if awk -v a="$t0" -v b="$(now_s)" -v l="$boot_timeout" 'BEGIN { exit !(b - a > l) }'; then
            kill "$qemu_pid" 2>/dev/null || true
            wait "$qemu_pid" 2>/dev/null || true
            qemu_pid=""
            log "no boot marker after ${boot_timeout}s; last console lines:"
            tail -n 15 "$console" >&2 || true
            return 1
        fi
        sleep 0.2
    done
    # qemu exited before the marker: the checks after the run name the reason.
    return 0
}

log "booting VM (smp=$smp mem=${mem}M timeout=${run_timeout}s nice=$nice_n) for $script; output in $out_dir"
# A boot that stalls before the guest script starts has no side effects, so it is retried: on a
# heavily loaded host a TCG boot has been seen to stall silently. Anything later is not retried.
attempt=1
until boot_vm; do
    [ "$attempt" -le "$boot_retries" ] ||
        DIE_STATUS=125 die "VM did not boot within ${boot_timeout}s in $attempt attempt(s) (console: $console)"
    attempt=$((attempt + 1))
    log "retrying the boot (attempt $attempt)"
done
qemu_status=0
wait "$qemu_pid" || qemu_status=$?
qemu_pid=""
t1="$(now_s)"
sleep 0.3 # let tail flush the last console lines

if [ "$qemu_status" -eq 124 ] || [ "$qemu_status" -eq 137 ]; then
    DIE_STATUS=124 die "VM run exceeded ${run_timeout}s and was killed (console: $console)"
fi
if [ "$qemu_status" -ne 0 ]; then
    cat "$run_dir/qemu.stdout" >&2
    DIE_STATUS=125 die "qemu exited with status $qemu_status (see above)"
fi
if ! grep -q '@@SPOOLBENCH-VM booted' "$console"; then
    panic="$(grep -m1 -o 'Kernel panic.*' "$console" || true)"
    DIE_STATUS=125 die "VM exited without booting${panic:+: $panic} (console: $console)"
fi
if setup="$(grep -o '@@SPOOLBENCH-VM setup-failed: [^@]*' "$console")"; then
    DIE_STATUS=125 die "guest setup failed: ${setup#*: } (console: $console)"
fi
marker="$(grep -o '@@SPOOLBENCH-VM exit=[0-9]*' "$console" | tail -n1 || true)"
[ -n "$marker" ] || DIE_STATUS=125 die "guest stopped without reporting an exit status (kernel panic? console: $console)"
rc="${marker##*=}"
if grep -q '@@SPOOLBENCH-VM guest-timeout' "$console"; then
    DIE_STATUS=124 die "guest script $script hit the guest-side limit of ${guest_limit}s (log: $out_dir/guest.log)"
fi
printf 'boot_s=%s total_s=%s guest_rc=%s\n' "$(elapsed "$t0" "${booted_at:-$t1}")" "$(elapsed "$t0" "$t1")" "$rc" >"$out_dir/vm-timing.txt"
log "VM finished in $(elapsed "$t0" "$t1") s, guest script exit status $rc"
if [ "$rc" -ne 0 ]; then
    DIE_STATUS="$rc" die "guest script $script failed with status $rc (log: $out_dir/guest.log)"
fi
exit 0
