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

# build_release_bins TARGET_DIR: the bench's release binaries in TARGET_DIR/release, the same
# four packages for every script (one feature resolution, so after one script it is a no-op for
# the next; the plant emulator alone would resolve its dependencies' features otherwise).
build_release_bins() {
    need_cmd cargo
    log "building the bench's release binaries (target dir $1)"
    (cd "$REPO_ROOT" && CARGO_TARGET_DIR="$1" timeout --foreground 1500 cargo build --release --locked -q \
        -p daemon -p rt-core -p plant-emulator -p cli --bins) ||
        die "building the release binaries failed"
}

# The CANopen scripts' guest runs the host's python in a chroot of the host's / with tmpfs over
# /tmp, /run and /dev/shm, so a checkout under one of them is invisible there.
need_checkout_outside_tmpfs() {
    case "$(realpath "$REPO_ROOT")/" in
        /tmp/* | /run/* | /dev/shm/*)
            die "the checkout $REPO_ROOT is under /tmp, /run or /dev/shm, which the guest's chroot of the host hides behind a tmpfs: clone the repository elsewhere to run the CANopen VM stage" ;;
    esac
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
