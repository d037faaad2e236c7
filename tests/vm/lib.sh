# Shared helpers of the VM harness scripts (sourced, not run): paths, logging, failing loudly.
# shellcheck shell=bash

VM_HARNESS_DIR="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO_ROOT="$(cd "$VM_HARNESS_DIR/../.." && pwd)"
# shellcheck disable=SC2034 # VM_WORK and VM_DEFAULT_KERNEL_ARGS are used by the sourcing scripts
# Everything downloaded or built lives here so that re-runs are fast; override to share a cache.
VM_WORK="${SPOOLBENCH_VM_WORK:-$REPO_ROOT/target/vm}"

# Extra kernel command line of the test VM; see run.sh --kernel-args. tsc=reliable: under TCG the
# kernel finds the vCPUs' TSCs "unsynchronised" and falls back to the emulated HPET, which makes
# every clock_gettime a ~1 us trip into qemu instead of a ~0.1 us vDSO read; qemu's TCG TSC is
# derived from one host clock, so it is in fact monotonic across vCPUs.
# shellcheck disable=SC2034
VM_DEFAULT_KERNEL_ARGS="${SPOOLBENCH_VM_KERNEL_ARGS:-tsc=reliable}"

# Host-side `timeout`s are `--foreground`: a plain `timeout` puts its command in a process group
# of its own, where the kill of an outer limit (ci.sh's stage timeout) never reaches it (seen: a
# cargo build outliving a timed-out CI stage).
log() { printf '[vm %(%H:%M:%S)T] %s\n' -1 "$*" >&2; }
die() {
    printf '[vm] ERROR: %s\n' "$*" >&2
    exit "${DIE_STATUS:-4}"
}

need_cmd() {
    local c
    for c in "$@"; do
        command -v "$c" >/dev/null 2>&1 ||
            die "'$c' not found: install the packages in tests/vm/apt-packages.txt (apt-get install --no-install-recommends \$(grep -v '^#' tests/vm/apt-packages.txt))"
    done
}

# Seconds since the epoch with milliseconds, for the timings the harness reports.
now_s() { date +%s.%N | cut -c1-14; }
elapsed() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.1f", b - a }'; }

# make_initrd BASE_CPIO_ZST STAGE_DIR OUT: the guest initramfs = an uncompressed cpio of STAGE_DIR
# followed by the compressed base. Uncompressed-first is the layout the kernel is known to unpack
# (it is how early microcode ships); files in both parts are taken from the later one, the base.
make_initrd() {
    local base="$1" stage="$2" out="$3"
    [ -f "$base" ] || die "make_initrd: no base initramfs $base"
    {
        (cd "$stage" && find . -print0 | LC_ALL=C sort -z |
            timeout --foreground 300 cpio --null -o -H newc --owner=0:0 --quiet) || die "cpio of $stage failed"
        cat "$base"
    } >"$out.tmp"
    mv "$out.tmp" "$out"
}
